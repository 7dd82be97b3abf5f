"""A launched run's access: who logs in as whom, and over what (foresight/bus/auth.py, tls.py).

`Access.for_run` issues the run's credentials before anything starts, under
runs/<run>/secrets/ (mode 0700, every file 0600): the router's user dictionary, one file
per node's user (world, orchestrator, robot-0 .. robot-(n-1), and spare robots n, n+1, ...
for replacements of lost ones), and with TLS a CA and a certificate per node. Every node
is then handed its own file's *path* (`--auth-file`), never a password; the summary and
the provenance name only whether auth and TLS were on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from foresight.bus import BusConfig, auth

__all__ = ["SECRETS_DIR", "Access", "spare_robots"]

SECRETS_DIR = "secrets"


def spare_robots(robots: int, replace_lost: bool) -> int:
    """Credentials for replacements, issued up front (the router reads its users once):
    as many as the fleet has robots, at least 4; none without --replace-lost."""
    return max(4, robots) if replace_lost else 0


@dataclass(frozen=True)
class Access:
    """o: the LaunchOptions; run: the run id. secrets / certs: None when auth / TLS is off."""

    o: Any
    run: str = ""
    secrets: auth.RunSecrets | None = None
    certs: Any = None  # foresight.bus.tls.RunCertificates
    robot_ids: frozenset[int] = frozenset()

    @classmethod
    def for_run(cls, o: Any, run: str, run_dir: Path, robots: int) -> Access:
        """Issue run `run`'s credentials (o.secured) and certificates (o.tls) under
        <run_dir>/secrets/, for the world, the orchestrator and `robots` robots plus the spares."""
        ids = frozenset(range(robots + spare_robots(robots, o.replace_lost)))
        users = [auth.WORLD, auth.ORCHESTRATOR, *map(auth.robot_user, sorted(ids))]
        if len(getattr(o, "hosts", ())) > 1:  # the routers of several hosts log in to each other
            users.append(auth.ROUTER)
        secrets = auth.RunSecrets(Path(run_dir).resolve() / SECRETS_DIR).create(users) if o.secured else None
        certs = None
        if o.tls:
            from foresight.bus.tls import make_certificates  # `cryptography` only when asked for

            certs = make_certificates(Path(run_dir).resolve() / SECRETS_DIR / "tls", users, run)
        return cls(o, run, secrets, certs, ids)

    @property
    def scheme(self) -> str:
        """The routers' endpoint scheme: tls with certificates, else tcp."""
        return "tls" if self.certs is not None else "tcp"

    def has_robot(self, rid: int) -> bool:
        """Whether robot rid can log in: it has a credential, or auth is off."""
        return self.secrets is None or rid in self.robot_ids

    def _tls(self, name: str) -> tuple[str, str, str] | tuple[None, None, None]:
        """(CA, certificate, key) of node `name`, or Nones without TLS."""
        return self.certs.files(name) if self.certs is not None else (None, None, None)

    def bus_config(self, endpoint: str, user: str) -> BusConfig:
        """A node's session: a client of the run's router, logged in as `user`."""
        ca, cert, key = self._tls(user)
        return BusConfig(mode="client", connect=(endpoint,), lease_ms=self.o.lease_ms,
                         auth_file=str(self.secrets.file(user)) if self.secrets is not None else None,
                         tls_ca=ca, tls_cert=cert, tls_key=key)

    def router_args(self) -> list[str]:
        """The router's flags beyond --listen: its user dictionary and ACL run, its certificate."""
        args: list[str] = []
        if self.secrets is not None:
            args += ["--users", str(self.secrets.users_file), "--acl-run", self.run]
        if self.certs is not None:
            ca, cert, key = self.certs.files("router")
            args += ["--tls-ca", ca, "--tls-cert", cert, "--tls-key", key]
        return args
