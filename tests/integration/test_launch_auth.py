"""`foresight launch` with its roles enforced (the default) and with --tls: real fleets.

The equivalence with the batch simulator under auth is tests/integration/test_equivalence.py
(auth is on by default there too); the roles themselves are tests/integration/test_auth.py.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from foresight.bus import Bus, BusConfig, BusError, auth
from foresight.bus.tls import make_certificates
from foresight.core.params import Config
from orchestrator.cli import main
from orchestrator.fleet.launch import LaunchOptions, launch
from orchestrator.fleet.supervise import Fleet
from tests.procs import wait_gone

pytestmark = pytest.mark.timeout(300)

CFG = Config().replace(run__runs=1, run__robots=3, obstacles__count=1, run__steps=20, run__method="pred")


def _cmdlines(pids) -> list[str]:
    out = []
    for pid in pids:
        try:
            out.append(Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:
            pass
    return out


def test_a_launch_with_auth_completes_and_no_password_leaves_the_secrets(tmp_path):
    pids, cmdlines = [], []

    def progress(info):
        if info["event"] == "started":  # every child is running: read their command lines now
            pids.extend(info["pids"].values())
            cmdlines.extend(_cmdlines(info["pids"].values()))

    summary = launch(CFG, LaunchOptions(out_root=tmp_path, run_id="sec"), progress=progress)
    assert wait_gone(pids, 10) == []
    assert summary["auth"] is True and summary["tls"] is False
    assert summary["ticks"] == 20 and summary["agents_lost"] == 0 and set(summary["exit_codes"].values()) == {0}
    run_dir = tmp_path / "sec"
    secrets = run_dir / "secrets"
    passwords = auth.read_credentials(secrets / "users")
    assert set(passwords) == {"world", "orchestrator", "robot-0", "robot-1", "robot-2"}
    assert (secrets.stat().st_mode & 0o777) == 0o700
    assert all((p.stat().st_mode & 0o777) == 0o600 for p in secrets.iterdir())
    assert len(cmdlines) == len(pids) >= 5 and any("--auth-file" in c for c in cmdlines)
    others = [p for p in run_dir.rglob("*") if p.is_file() and secrets not in p.parents]
    assert any(p.name == "router.log" for p in others) and any(p.parent.name == "options" for p in others)
    for pw in passwords.values():
        assert not any(pw in c for c in cmdlines), "a password on a command line"
        leaks = [p for p in others if pw.encode() in p.read_bytes()]
        assert leaks == [], f"a password in {leaks}"


def test_a_tls_launch_completes(tmp_path):
    pids = []
    summary = launch(CFG.replace(run__method="naive"), LaunchOptions(out_root=tmp_path, run_id="tls", tls=True),
                     progress=lambda info: pids.extend(info.get("pids", {}).values()))
    assert wait_gone(pids, 10) == []
    assert summary["router"].startswith("tls/127.0.0.1:") and summary["tls"] is True and summary["auth"] is True
    assert summary["ticks"] == 20 and summary["agents_lost"] == 0 and set(summary["exit_codes"].values()) == {0}
    assert (tmp_path / "tls" / "secrets" / "tls" / "ca.pem").is_file()


def test_a_tls_router_wants_the_runs_certificate_and_the_password(tmp_path):
    users = [auth.WORLD, "robot-0"]
    secrets = auth.RunSecrets(tmp_path / "secrets").create(users)
    certs = make_certificates(tmp_path / "tls", users, "tlsrun")
    strangers = make_certificates(tmp_path / "other", users, "other")  # another run's CA
    with Fleet(tmp_path) as fleet:
        ca, cert, key = certs.files("router")
        endpoint = fleet.start_router(scheme="tls", extra=["--users", str(secrets.users_file), "--acl-run", "tlsrun",
                                                           "--tls-ca", ca, "--tls-cert", cert, "--tls-key", key])
        pids = [c.pid for c in fleet.children]

        async def opens(files, user="robot-0") -> bool:
            ca, cert, key = files.files(user)
            try:
                async with Bus(BusConfig(mode="client", connect=(endpoint,), connect_timeout_ms=1500, tls_ca=ca,
                                         tls_cert=cert, tls_key=key, auth_file=str(secrets.file(user)))):
                    return True
            except BusError:
                return False

        async def go():
            assert await opens(certs)
            assert not await opens(strangers)  # the right password, a certificate of another CA

        asyncio.run(go())
    assert wait_gone(pids, 10) == []


def test_bad_auth_options_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["launch", "--out", str(tmp_path), "--router", "tcp/127.0.0.1:1", "--tls"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--router" in err[0]
    assert main(["secrets", "--robots", "0", "--out", str(tmp_path / "s")]) == 2
