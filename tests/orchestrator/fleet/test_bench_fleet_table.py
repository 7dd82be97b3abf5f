"""`foresight bench fleet`'s table: one line per N and run, the fleet's share of each barrier on
that barrier's line (no processes: a made-up result)."""

from orchestrator.fleet.bench import footer, percent_of, table


def _run(rate, p50, deliveries, mem=None, cpu=None):
    return {"ticks_per_second": rate, "tick_p50_ms": p50, "tick_p99_ms": 2 * p50, "up_seconds": 1.5,
            "deliveries_per_agent_tick": deliveries, "memory_mib": mem, "cpu_ms_per_agent_tick": cpu}


def test_table_gives_the_fleet_as_a_share_of_each_barrier():
    bare, traffic, fleet = _run(134.8, 7.0, 1.0), _run(50.6, 19.0, 8.2), _run(38.0, 25.0, 7.9, {"pss": 8.8, "rss": 86.0}, 1.482)
    row = {"robots": 80, "barrier": bare, "traffic": traffic, "fleet": fleet, "load_average": [3.14, 2.0, 1.0],
           "percent_of_barrier": percent_of(fleet, bare), "percent_of_traffic": percent_of(fleet, traffic)}
    assert (row["percent_of_barrier"], row["percent_of_traffic"]) == (28.2, 75.1)
    lines = table([row]).splitlines()
    assert len(lines) == 2 + 3
    assert lines[2] == "| 80 | bare barrier | 134.8 | 28 % | 7.0 / 14.0 | 1.0 | – | – / – | 1.5 | 3.1 |"
    assert lines[3] == "| 80 | same-traffic barrier | 50.6 | 75 % | 19.0 / 38.0 | 8.2 | – | – / – | 1.5 | 3.1 |"
    assert lines[4] == "| 80 | fleet | 38.0 | – | 25.0 / 50.0 | 7.9 | 1.48 | 8.8 / 86.0 | 1.5 | 3.1 |"


def test_a_missing_rate_gives_no_share():
    assert percent_of(_run(None, 1.0, 1.0), _run(10.0, 1.0, 1.0)) is None
    assert percent_of(_run(5.0, 1.0, 1.0), _run(0.0, 1.0, 1.0)) is None


def test_footer_names_the_machine_and_its_load():
    res = {"method": "pred", "obstacles": 3, "date": "2026-12-16 18:55:25 UTC", "seconds": 428.2,
           "machine": {"cpus": 2, "cpu_model": "AMD EPYC", "load_average_1_5_15": (39.031, 32.26, 21.69)}}
    assert footer(res) == ("pred, m = 3; machine: 2 cpus (AMD EPYC), load average (1, 5, 15 min) "
                           "(39.03, 32.26, 21.69); 2026-12-16 18:55:25 UTC; 428.2 s")
