"""Credentials and Zenoh configurations for a secure deployment (``swarm certs``).

A secure deployment is a star: one router that authenticates every process (TLS with
mutual certificates, or user/password) and enforces an access-control list (ACL), and
every other process its client. The ACL names each process by its certificate's common
name (or its user name): ``sim``, ``agent-<robot>``, ``bridge-<robot>``, ``recorder``,
``monitor``. It lets only the world (the simulator, or robot X's bridge for X) publish
sensor keys, only robot X's agent publish X's commands, and only agents use the
knowledge exchange. Certificates are made with the system ``openssl``; docs/security.md
explains the profile, ``deploy/secure/`` holds an example generated for the lab.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm.files import make_folder
from swarm.keys import check_name

AUTHS = ("tls", "usrpwd")
OBSERVERS = ("recorder", "monitor")
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
# What a world (simulator or bridge) publishes about each robot.
SENSOR_STREAMS = ("odom", "sonar", "fiducials", "power", "task/state", "status", "event", "sense")
DEFAULT_TLS_LISTEN = "tls/127.0.0.1:7447"
DEFAULT_TCP_LISTEN = "tcp/127.0.0.1:7447"
DEFAULT_SAN = ("DNS:localhost", "IP:127.0.0.1")


class CertError(RuntimeError):
    """Credentials could not be made (openssl missing or failing, a bad name)."""


def process_names(robots: Sequence[str], bridges: bool = False) -> list[str]:
    """Every process identity of a deployment, as certificate common names."""
    names = ["sim"]
    names += [f"agent-{check_name('robot name', r)}" for r in robots]
    if bridges:
        names += [f"bridge-{r}" for r in robots]
    return names + list(OBSERVERS)


def _rule(rule_id: str, messages: Sequence[str], keys: Sequence[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": ["ingress"],
        "messages": list(messages),
        "key_exprs": [f"swarm/*/{k}" if k != "**" else "swarm/**" for k in keys],
    }


def _world_rules(rid: str, robot: str) -> list[dict[str, Any]]:
    """What the world of ``robot`` (``*``: every robot, the simulator) may send."""
    rk = f"robot/{robot}"
    puts = [f"{rk}/{s}" for s in SENSOR_STREAMS]
    if robot == "*":
        puts += ["clock", "world/state", "sim/health", "batch/sense", "batch/status"]
    subs = [f"{rk}/cmd/*"] + (["batch/cmd/*"] if robot == "*" else [])
    return [
        _rule(f"{rid}-put", ["put"], puts),
        _rule(f"{rid}-sub", ["declare_subscriber"], subs),
        _rule(f"{rid}-geometry", ["declare_queryable", "reply"], [f"{rk}/sonar/geometry"]),
        _rule(
            f"{rid}-tokens",
            ["liveliness_token"],
            (["alive/sim"] if robot == "*" else []) + [f"alive/robot/{robot}"],
        ),
        _rule(
            f"{rid}-watch",
            ["declare_liveliness_subscriber", "liveliness_query"],
            ["alive/agent/*", "alive/observer/*"],
        ),
    ]


def _agent_rules(rid: str, robot: str) -> list[dict[str, Any]]:
    rk = f"robot/{robot}"
    return [
        _rule(
            f"{rid}-put",
            ["put"],
            [
                f"{rk}/cmd/vel",
                f"{rk}/cmd/task",
                f"agent/{robot}/telemetry",
                f"agent/{robot}/telemetry/exchange",
            ],
        ),
        _rule(f"{rid}-sub", ["declare_subscriber"], [f"{rk}/**", "world/state", "clock"]),
        _rule(f"{rid}-query", ["query"], [f"{rk}/sonar/geometry", "exchange/**"]),
        _rule(f"{rid}-exchange", ["declare_queryable", "reply"], ["exchange/**"]),
        _rule(f"{rid}-token", ["liveliness_token"], [f"alive/agent/{robot}"]),
        _rule(f"{rid}-watch", ["declare_liveliness_subscriber", "liveliness_query"], ["alive/**"]),
    ]


def _observer_rules(rid: str, name: str) -> list[dict[str, Any]]:
    return [
        _rule(f"{rid}-sub", ["declare_subscriber", "declare_liveliness_subscriber"], ["**"]),
        _rule(f"{rid}-liveliness-query", ["liveliness_query"], ["**"]),
        _rule(f"{rid}-token", ["liveliness_token"], [f"alive/observer/{name}"]),
    ]


def access_control(
    robots: Sequence[str], auth: str = "tls", bridges: bool = False
) -> dict[str, Any]:
    """The router's ``access_control`` block: deny by default, allow each process what
    its role needs. Only ingress (what a process sends) is restricted; the router may
    pass on to any authenticated process whatever some other process was allowed to send."""
    if auth not in AUTHS:
        raise CertError(f"unknown authentication {auth!r}: {' or '.join(AUTHS)}")
    field = "cert_common_names" if auth == "tls" else "usernames"
    names = process_names(robots, bridges)
    rules: list[dict[str, Any]] = [
        {
            "id": "deliver",
            "permission": "allow",
            "flows": ["egress"],
            "messages": list(MESSAGES),
            "key_exprs": ["swarm/**"],
        }
    ]
    policies: list[dict[str, Any]] = []
    for name in names:
        if name == "sim":
            own = _world_rules(name, "*")
        elif name.startswith("agent-"):
            own = _agent_rules(name, name.removeprefix("agent-"))
        elif name.startswith("bridge-"):
            own = _world_rules(name, name.removeprefix("bridge-"))
        else:
            own = _observer_rules(name, name)
        rules += own
        policies.append(
            {"id": name, "rules": ["deliver"] + [r["id"] for r in own], "subjects": [name]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": name, field: [name]} for name in names],
        "policies": policies,
    }


def _scouting() -> dict[str, Any]:
    return {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def router_config(
    robots: Sequence[str],
    certs: Path,
    auth: str = "tls",
    listen: str | None = None,
    bridges: bool = False,
) -> dict[str, Any]:
    """The secure router: authenticates every link and enforces the ACL."""
    acl = access_control(robots, auth, bridges)
    if auth == "tls":
        link: dict[str, Any] = {
            "protocols": ["tls"],
            "tls": {
                "root_ca_certificate": str(certs / "ca.pem"),
                "listen_certificate": str(certs / "router.pem"),
                "listen_private_key": str(certs / "router.key"),
                "enable_mtls": True,
            },
        }
        transport: dict[str, Any] = {"link": link}
    else:
        transport = {"auth": {"usrpwd": {"dictionary_file": str(certs / "users.txt")}}}
    return {
        "mode": "router",
        "listen": {
            "endpoints": [listen or (DEFAULT_TLS_LISTEN if auth == "tls" else DEFAULT_TCP_LISTEN)]
        },
        "scouting": _scouting(),
        "transport": transport,
        "access_control": acl,
    }


def client_config(
    name: str,
    certs: Path,
    auth: str = "tls",
    connect: str | None = None,
    password: str | None = None,
) -> dict[str, Any]:
    """The configuration of process ``name``, a client of the secure router."""
    if auth == "tls":
        transport: dict[str, Any] = {
            "link": {
                "tls": {
                    "root_ca_certificate": str(certs / "ca.pem"),
                    "connect_certificate": str(certs / f"{name}.pem"),
                    "connect_private_key": str(certs / f"{name}.key"),
                    "enable_mtls": True,
                }
            }
        }
    else:
        transport = {"auth": {"usrpwd": {"user": name, "password": password or "PASSWORD"}}}
    default = DEFAULT_TLS_LISTEN if auth == "tls" else DEFAULT_TCP_LISTEN
    return {
        "mode": "client",
        "connect": {"endpoints": [connect or default], "timeout_ms": 10000},
        "scouting": _scouting(),
        "transport": transport,
    }


def json5_text(config: dict[str, Any], header: str) -> str:
    """A configuration as json5 (JSON with a comment header)."""
    lines = [f"// {line}".rstrip() for line in header.strip().splitlines()]
    return "\n".join(lines) + "\n" + json.dumps(config, indent=2) + "\n"


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertError("openssl is not installed (it makes the certificates)")
    done = subprocess.run([exe, *args], capture_output=True, text=True)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["failed"])[-1]
        raise CertError(f"openssl {args[0]}: {last}")


def _new_key_args(key: Path) -> list[str]:
    return [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
        "-keyout",
        str(key),
    ]


def make_ca(out: Path, days: int = 3650, name: str = "zenoh-swarm CA") -> Path:
    """A new certificate authority: ``ca.pem`` and ``ca.key`` (keep that one offline)."""
    out.mkdir(parents=True, exist_ok=True)
    key, cert = out / "ca.key", out / "ca.pem"
    _openssl(
        "req", "-x509", *_new_key_args(key), "-out", str(cert), "-days", str(days),
        "-subj", f"/CN={name}",
        "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign",
    )  # fmt: skip
    key.chmod(0o600)
    return cert


def make_cert(out: Path, name: str, san: Sequence[str] = DEFAULT_SAN, days: int = 825) -> Path:
    """A certificate ``NAME.pem`` (with ``NAME.key``) whose common name is ``name``,
    signed by the CA in ``out``, good for both ends of a TLS link."""
    check_name("certificate name", name)
    key, cert, csr = out / f"{name}.key", out / f"{name}.pem", out / f"{name}.csr"
    ext = "\n".join(
        [
            "basicConstraints=critical,CA:FALSE",
            "keyUsage=critical,digitalSignature,keyEncipherment",
            "extendedKeyUsage=serverAuth,clientAuth",
            f"subjectAltName={','.join(san)}",
        ]
    )
    with tempfile.NamedTemporaryFile("w", suffix=".cnf", dir=out, delete=False) as fh:
        fh.write(ext + "\n")
    try:
        _openssl("req", "-new", *_new_key_args(key), "-out", str(csr), "-subj", f"/CN={name}")
        key.chmod(0o600)
        _openssl(
            "x509", "-req", "-in", str(csr), "-CA", str(out / "ca.pem"),
            "-CAkey", str(out / "ca.key"), "-set_serial", str(secrets.randbits(63)),
            "-days", str(days), "-out", str(cert), "-extfile", fh.name,
        )  # fmt: skip
    finally:
        os.unlink(fh.name)
        csr.unlink(missing_ok=True)
    return cert


HEADER = """zenoh-swarm secure profile ({auth}), made by `swarm certs`. {what}
Every process is a client of this router: peers linked by gossip would bypass its ACL."""


def write_deployment(
    out: Path,
    robots: Sequence[str],
    auth: str = "tls",
    router_listen: str | None = None,
    bridges: bool = False,
    san: Sequence[str] = (),
    days: int = 825,
) -> list[Path]:
    """Credentials and Zenoh configurations for every process of a deployment, in ``out``.

    TLS: a CA (kept if ``out`` already has one, so that robots can be added later) and a
    certificate per process. usrpwd: ``users.txt`` with a new random password per process.
    Either way ``router.json5`` (with the ACL) and one ``NAME.json5`` per process.
    """
    if auth not in AUTHS:
        raise CertError(f"unknown authentication {auth!r}: {' or '.join(AUTHS)}")
    make_folder(out, CertError, "the credentials")
    out = out.resolve()
    names = process_names(robots, bridges)
    written: list[Path] = []
    passwords: dict[str, str] = {}
    if auth == "tls":
        if not (out / "ca.key").is_file():
            written.append(make_ca(out))
        written.append(make_cert(out, "router", (*DEFAULT_SAN, *san), days))
        written += [make_cert(out, name, DEFAULT_SAN, days) for name in names]
    else:
        passwords = {name: secrets.token_urlsafe(18) for name in names}
        users = out / "users.txt"
        users.write_text("".join(f"{n}:{p}\n" for n, p in passwords.items()))
        users.chmod(0o600)
        written.append(users)
    connect = router_listen or (DEFAULT_TLS_LISTEN if auth == "tls" else DEFAULT_TCP_LISTEN)
    router = out / "router.json5"
    router.write_text(
        json5_text(
            router_config(robots, out, auth, router_listen, bridges),
            HEADER.format(auth=auth, what="The router: `swarm router --config router.json5`."),
        )
    )
    written.append(router)
    for name in names:
        path = out / f"{name}.json5"
        path.write_text(
            json5_text(
                client_config(name, out, auth, connect, passwords.get(name)),
                HEADER.format(auth=auth, what=f"Process {name}: `--zenoh-config {name}.json5`."),
            )
        )
        if auth == "usrpwd":
            path.chmod(0o600)
        written.append(path)
    return written
