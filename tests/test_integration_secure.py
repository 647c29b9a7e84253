"""The secure profile: an authenticating router with an access-control list, every process
its client (deploy/secure, docs/security.md). Each denial is checked next to a control
that shows the same action succeeding for whoever is allowed it."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from swarm.certs import client_config, json5_text, make_ca, make_cert, router_config
from swarm.keys import WorldKeys
from swarm.messages import ExchangeEvent, Odometry, Telemetry, VelocityCommand, decode
from swarm.transport import free_port
from tests.procs import Observer, new_endpoint

ROOT = Path(__file__).resolve().parents[1]
SECURE = ROOT / "deploy" / "secure"
ROBOTS = ["r0", "r1"]
FAIL_MS = 1000  # connect timeout of the sessions that must fail: bounds the failure only


def swarm_certs(out: Path, *args: str) -> list[Path]:
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "certs", str(out), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    return [Path(line) for line in done.stdout.split()]


@pytest.fixture(scope="module")
def tls_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tls")
    swarm_certs(out, "--robot", "r0", "--robot", "r1")
    return out


@pytest.fixture(scope="module")
def pwd_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("usrpwd")
    swarm_certs(out, "--robot", "r0", "--robot", "r1", "--auth", "usrpwd")
    return out


def read_json5(path: Path) -> dict[str, Any]:
    """Our json5 files are JSON after a comment header."""
    text = "\n".join(ln for ln in path.read_text().splitlines() if not ln.lstrip().startswith("//"))
    return json.loads(text)


def config(conf: dict[str, Any], endpoint: str, **extra: Any) -> zenoh.Config:
    cfg = zenoh.Config.from_json5(json.dumps(conf))
    key = "listen/endpoints" if conf["mode"] == "router" else "connect/endpoints"
    cfg.insert_json5(key, json.dumps([endpoint]))
    for k, v in extra.items():
        cfg.insert_json5(k, json.dumps(v))
    return cfg


def open_as(folder: Path, name: str, endpoint: str) -> zenoh.Session:
    return zenoh.open(config(read_json5(folder / f"{name}.json5"), endpoint))


def cannot_open(conf: dict[str, Any], endpoint: str) -> bool:
    try:
        session = zenoh.open(config(conf, endpoint, **{"connect/timeout_ms": FAIL_MS}))
    except Exception as exc:  # zenoh's ZError
        # Refused at the link or the handshake, not by a mistake in the configuration.
        assert "Unable to connect" in str(exc), exc
        return True
    session.close()
    return False


def test_swarm_certs_names_every_process_and_every_config_stays_on_loopback(tls_dir, pwd_dir):
    names = ["sim", "agent-r0", "agent-r1", "recorder", "monitor"]
    for name in ["router", *names]:
        pem = tls_dir / f"{name}.pem"
        ok = subprocess.run(
            ["openssl", "verify", "-CAfile", str(tls_dir / "ca.pem"), str(pem)],
            capture_output=True,
            text=True,
        )
        assert ok.returncode == 0, ok.stdout + ok.stderr
        text = subprocess.run(
            ["openssl", "x509", "-in", str(pem), "-noout", "-subject", "-ext", "subjectAltName"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        assert re.search(rf"CN\s*=\s*{name}\b", text) and "IP Address:127.0.0.1" in text
        assert (tls_dir / f"{name}.key").stat().st_mode & 0o077 == 0
    assert (tls_dir / "ca.key").stat().st_mode & 0o077 == 0
    assert (pwd_dir / "users.txt").stat().st_mode & 0o077 == 0
    users = dict(line.split(":", 1) for line in (pwd_dir / "users.txt").read_text().split())
    assert sorted(users) == sorted(names) and len(set(users.values())) == len(names)
    for folder, field in ((tls_dir, "cert_common_names"), (pwd_dir, "usernames")):
        router = read_json5(folder / "router.json5")
        acl = router["access_control"]
        assert acl["enabled"] and acl["default_permission"] == "deny"
        assert [s[field] for s in acl["subjects"]] == [[n] for n in names]
        for conf in [router, *(read_json5(folder / f"{n}.json5") for n in names)]:
            assert conf["scouting"] == {
                "multicast": {"enabled": False},
                "gossip": {"enabled": False},
            }
            for ep in conf.get("listen", conf.get("connect"))["endpoints"]:
                assert "/127.0.0.1:" in ep
            assert conf["mode"] == ("router" if conf is router else "client")


def test_deploy_secure_holds_what_swarm_certs_makes_for_the_lab():
    certs = Path("/etc/zenoh-swarm/secure")
    lab = ["r0", "r1", "r2"]
    assert read_json5(SECURE / "router-tls.json5") == router_config(lab, certs, "tls")
    assert read_json5(SECURE / "router-usrpwd.json5") == router_config(lab, certs, "usrpwd")
    assert read_json5(SECURE / "agent-r0-tls.json5") == client_config("agent-r0", certs, "tls")
    assert read_json5(SECURE / "agent-r0-usrpwd.json5") == client_config(
        "agent-r0", certs, "usrpwd"
    )
    assert "gossip" in (SECURE / "README.md").read_text()
    assert json5_text({}, "a\nb").startswith("// a\n// b\n")


def test_no_credentials_a_wrong_password_or_another_ca_cannot_connect(tls_dir, pwd_dir, tmp_path):
    ep = f"tls/127.0.0.1:{free_port()}"
    router = zenoh.open(config(read_json5(tls_dir / "router.json5"), ep))
    try:
        good = read_json5(tls_dir / "agent-r0.json5")
        assert not cannot_open(good, ep)  # the control: the right certificate connects
        bare = json.loads(json.dumps(good))
        tls = bare["transport"]["link"]["tls"]
        del tls["connect_certificate"], tls["connect_private_key"]
        assert cannot_open(bare, ep), "a client without a certificate connected"
        other = tmp_path / "other"
        make_ca(other, name="another CA")
        make_cert(other, "agent-r0")  # the right name, signed by another CA
        forged = json.loads(json.dumps(good))
        forged["transport"]["link"]["tls"].update(
            connect_certificate=str(other / "agent-r0.pem"),
            connect_private_key=str(other / "agent-r0.key"),
        )
        assert cannot_open(forged, ep), "a certificate from another CA connected"
        plain = {"mode": "client", "scouting": good["scouting"]}
        assert cannot_open(plain, ep.replace("tls/", "tcp/")), "plain TCP reached a TLS router"
    finally:
        router.close()

    ep = new_endpoint()
    router = zenoh.open(config(read_json5(pwd_dir / "router.json5"), ep))
    try:
        good = read_json5(pwd_dir / "agent-r0.json5")
        assert not cannot_open(good, ep)
        anonymous = {k: v for k, v in good.items() if k != "transport"}
        assert cannot_open(anonymous, ep), "a client without credentials connected"
        wrong = json.loads(json.dumps(good))
        wrong["transport"]["auth"]["usrpwd"]["password"] += "x"
        assert cannot_open(wrong, ep), "a wrong password connected"
        swapped = json.loads(json.dumps(good))
        swapped["transport"]["auth"]["usrpwd"]["user"] = "agent-r1"  # r0's password
        assert cannot_open(swapped, ep), "another user's password connected"
    finally:
        router.close()


def moved(track: list[Odometry]) -> float:
    return ((track[-1].x - track[0].x) ** 2 + (track[-1].y - track[0].y) ** 2) ** 0.5


def test_an_authenticated_agent_of_r1_cannot_move_r0(procs, tls_dir):
    ep, wid = f"tls/127.0.0.1:{free_port()}", "acl-move"
    procs.start("router", "router", "--config", str(tls_dir / "router.json5"), "--listen", ep)
    sim = ["--zenoh-config", str(tls_dir / "sim.json5"), "--connect", ep, "--world-id", wid]
    procs.start("sim", "sim", *sim, "--robots", "2", "--rtf", "2", "--no-wait-for-agents")
    make_cert(tls_dir, "intruder")  # signed by the deployment's CA, but not in the ACL
    intruder_conf = client_config("intruder", tls_dir)
    obs = Observer(ep, wid, mode="client", config_file=tls_dir / "monitor.json5")
    sessions: list[zenoh.Session] = []
    try:
        for r in ROBOTS:
            obs.watch_odometry(r)
        agent_r1 = open_as(tls_dir, "agent-r1", ep)
        sessions.append(agent_r1)
        intruder = zenoh.open(config(intruder_conf, ep))
        sessions.append(intruder)
        keys = WorldKeys(wid)
        go = VelocityCommand(-1, 0.5, 0.0).encode()
        obs.wait_for(lambda: all(obs.odom.get(r) for r in ROBOTS), "odometry of both robots")
        start = {r: len(obs.odom[r]) - 1 for r in ROBOTS}

        def track(r: str) -> list[Odometry]:
            return obs.odom[r][start[r] :]

        def drive(sessions_keys: list[tuple[zenoh.Session, str]], until: Any, what: str) -> None:
            # Each round puts the commands that must be denied first, on the same sessions
            # and priority as the allowed one, so they would have arrived before it.
            deadline = time.monotonic() + 60
            while not until():
                assert time.monotonic() < deadline, f"timed out waiting for {what}"
                for session, key in sessions_keys:
                    session.put(key, go)
                obs._take(0.05)

        # r1's agent commands r0 and r1; an intruder with a CA-signed certificate, r0.
        drive(
            [
                (agent_r1, keys.robot("r0").cmd_vel),
                (intruder, keys.robot("r0").cmd_vel),
                (agent_r1, keys.robot("r1").cmd_vel),
            ],
            lambda: moved(track("r1")) > 0.3,
            "r1 to move 0.3 m",
        )
        assert moved(track("r0")) < 0.01, "r0 moved on commands of r1's agent or the intruder"
        assert all(o.v == 0.0 for o in track("r0"))
        # The control: r0's own agent moves r0 at once.
        agent_r0 = open_as(tls_dir, "agent-r0", ep)
        sessions.append(agent_r0)
        drive([(agent_r0, keys.robot("r0").cmd_vel)], lambda: moved(track("r0")) > 0.3, "r0")
    finally:
        for s in sessions:
            s.close()
        obs.close()


def exchange_check(folder: Path, acl: bool) -> tuple[list[bytes], list[str], list[bytes]]:
    """Agent r1 and two authenticated non-agents (the simulator's and the recorder's
    identities) declare exchange queryables; agent r0 asks. Returns r0's answers, who was
    asked, and the answers a non-agent got to its own question."""
    conf = read_json5(folder / "router.json5")
    if not acl:
        del conf["access_control"]
    ep = conf["listen"]["endpoints"][0].rsplit(":", 1)[0] + f":{free_port()}"
    router = zenoh.open(config(conf, ep))
    wid = "acl-exchange"
    k = WorldKeys(wid)
    keys = [k.exchange_all, k.exchange_cell(0, 0)]
    asked: list[str] = []
    sessions: list[zenoh.Session] = []
    entities: list[Any] = []

    def answer_as(name: str) -> Any:
        def on_query(query: zenoh.Query) -> None:
            asked.append(name)
            query.reply(str(query.key_expr), name.encode())
            query.drop()

        return on_query

    try:
        tokens = {"sim": k.alive_sim, "recorder": k.alive_observer("recorder")}
        tokens["agent-r1"] = WorldKeys(wid).robot("r1").alive_agent
        for name, token in tokens.items():
            s = open_as(folder, name, ep)
            sessions.append(s)
            entities += [s.declare_queryable(key, answer_as(name)) for key in keys]
            # After the queryables, on the same link: once r0 sees the token, the router
            # has handled the queryables' declarations (allowed or not).
            entities.append(s.liveliness().declare_token(token))
        asker = open_as(folder, "agent-r0", ep)
        sessions.append(asker)
        seen: set[str] = set()
        entities.append(
            asker.liveliness().declare_subscriber(
                f"{k.prefix}/alive/**", lambda s: seen.add(str(s.key_expr)), history=True
            )
        )
        deadline = time.monotonic() + 30
        while seen != set(tokens.values()):
            assert time.monotonic() < deadline, f"tokens seen: {seen}"
            time.sleep(0.01)

        def ask(session: zenoh.Session) -> list[bytes]:
            got = []
            for key in keys:
                for reply in session.get(
                    key,
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                    timeout=2.0,
                    allowed_destination=zenoh.Locality.REMOTE,
                ):
                    if reply.ok is not None:
                        got.append(reply.ok.payload.to_bytes())
            return got

        answers = ask(asker)
        asked_by_agent = list(asked)
        by_recorder = ask(sessions[1])
        return answers, asked_by_agent, by_recorder
    finally:
        for e in reversed(entities):
            e.undeclare()
        for s in sessions:
            s.close()
        router.close()


@pytest.mark.parametrize("auth", ["tls", "usrpwd"])
def test_only_agents_answer_or_ask_the_knowledge_exchange(auth, tls_dir, pwd_dir):
    folder = tls_dir if auth == "tls" else pwd_dir
    answers, asked, by_recorder = exchange_check(folder, acl=True)
    assert sorted(answers) == [b"agent-r1", b"agent-r1"]  # one on each key
    assert asked == ["agent-r1", "agent-r1"], "a non-agent was asked"
    assert by_recorder == [], "a non-agent's question was answered"


def test_without_the_acl_the_same_check_sees_the_impostors(tls_dir):
    """The control of the test above: with the ACL off, non-agents do answer and ask."""
    answers, asked, by_recorder = exchange_check(tls_dir, acl=False)
    assert sorted(answers) == sorted([b"agent-r1", b"recorder", b"sim"] * 2)
    assert sorted(set(asked)) == ["agent-r1", "recorder", "sim"]
    assert b"agent-r1" in by_recorder


def hybrid_world(tmp_path: Path) -> Path:
    path = tmp_path / "world.toml"
    path.write_text(
        "[world]\nrobots = 2\nspawn_points = [[1.0, 1.0], [2.0, 1.0]]\n[exchange]\nperiod_s = 5.0\n"
        # Answers always in time, whatever the load: the runs must not depend on the wall clock.
        "timeout_s = 10.0\n"
    )
    return path


def hybrid_run(
    procs, tmp_path: Path, secure: Path | None, wid: str, duration: float = 30.0
) -> dict[str, Any]:
    """A hybrid world of two robots 1 m apart, every process a router's client."""
    world = hybrid_world(tmp_path)
    if secure is None:
        ep = new_endpoint()
        procs.start(f"{wid}-router", "router", "--listen", ep)
        conf = {name: ROOT / "deploy" / "client.json5" for name in ("sim", "r0", "r1", "obs")}
    else:
        ep = f"tls/127.0.0.1:{free_port()}"
        procs.start(
            f"{wid}-router", "router", "--config", str(secure / "router.json5"), "--listen", ep
        )
        conf = {"sim": secure / "sim.json5", "obs": secure / "monitor.json5"}
        conf.update({r: secure / f"agent-{r}.json5" for r in ROBOTS})
    common = ["--world", str(world), "--world-id", wid, "--connect", ep, "--seed", "5"]
    t0 = time.monotonic()
    procs.start(
        f"{wid}-sim",
        "sim",
        *common,
        "--zenoh-config",
        str(conf["sim"]),
        "--duration",
        str(duration),
        "--observer",
        "monitor",
    )
    obs = Observer(ep, wid, mode="client", config_file=conf["obs"])
    telemetry: dict[str, list[Telemetry]] = {r: [] for r in ROBOTS}
    events: list[tuple[str, ExchangeEvent]] = []

    def on_telemetry(sample: zenoh.Sample) -> None:
        name = obs.keys.robot_of(str(sample.key_expr)) or "?"
        telemetry[name].append(decode(Telemetry, sample.payload.to_bytes()))

    def on_event(sample: zenoh.Sample) -> None:
        name = obs.keys.robot_of(str(sample.key_expr)) or "?"
        events.append((name, decode(ExchangeEvent, sample.payload.to_bytes())))

    try:
        s = obs.session
        obs.entities.append(s.declare_subscriber(obs.keys.all_telemetry, on_telemetry))
        obs.entities.append(s.declare_subscriber(obs.keys.all_exchange_events, on_event))
        for r in ROBOTS:
            args = ["--robot", r, "--mode", "hybrid", *common, "--zenoh-config", str(conf[r])]
            procs.start(f"{wid}-{r}", "agent", *args)
        obs.wait_for(lambda: obs.agents == set(ROBOTS), "both agents")
        obs.declare_observer_token("monitor")
        obs.wait_for(obs.ended, "the end of the world")
        # The last status samples and telemetry come on other subscriptions: wait for them.
        end = obs.world_states[-1].time
        obs.wait_for(lambda: all(obs.sim_time(r) >= end for r in ROBOTS), "the last status")
        obs.wait_for(lambda: all(telemetry[r] and telemetry[r][-1].final for r in ROBOTS), "finals")
        for name in ("sim", *ROBOTS):
            assert procs.wait(f"{wid}-{name}") == 0, procs.log(f"{wid}-{name}")
        wall = time.monotonic() - t0
        finals = {r: [t for t in telemetry[r] if t.final] for r in ROBOTS}
        return {
            "wall": wall,
            "end": obs.world_states[-1].time,
            "status": {
                r: [(s.time, s.x, s.y, s.levels, s.deaths) for s in obs.status[r]] for r in ROBOTS
            },
            "final": {r: (f[-1].thresholds, f[-1].q, f[-1].updates) for r, f in finals.items()},
            "exchanges": sorted((n, e.tick, e.role, e.peers, e.after) for n, e in events),
            "dropped": [procs.log(f"{wid}-{n}").count("dropped sample") for n in ("sim", *ROBOTS)],
        }
    finally:
        obs.close()


def test_a_hybrid_run_under_the_secure_profile_behaves_as_without_it(procs, tmp_path, tls_dir):
    plain = hybrid_run(procs, tmp_path, None, "plain")
    secure = hybrid_run(procs, tmp_path, tls_dir, "secure")
    print(f"\nhybrid 30 s, 2 robots: plain {plain['wall']:.1f} s, secure {secure['wall']:.1f} s")
    assert plain["end"] == secure["end"] == 30.0
    assert len(plain["status"]["r0"]) >= 30
    for r in ROBOTS:
        diff = [(a, b) for a, b in zip(plain["status"][r], secure["status"][r]) if a != b]
        assert not diff, f"{r} first differs at {diff[0]}"
    assert secure["status"] == plain["status"]
    assert secure["final"] == plain["final"]
    assert all(plain["final"][r][2] > 0 for r in ROBOTS)  # they learnt something
    roles = {role for _, _, role, peers, _ in secure["exchanges"] if peers == 1}
    assert roles == {"asker", "peer"}  # the knowledge exchange ran through the ACL
    assert secure["exchanges"] == plain["exchanges"]
    assert secure["dropped"] == plain["dropped"] == [0, 0, 0]


def allowed(acl: dict[str, Any], who: str, message: str, key: str) -> bool:
    """Whether the ACL lets ``who`` send ``message`` on ``key`` (ingress), by Zenoh's own
    inclusion of key expressions."""
    rules = {r["id"]: r for r in acl["rules"]}
    policy = next(p for p in acl["policies"] if p["subjects"] == [who])
    return any(
        message in rules[rid]["messages"]
        and "ingress" in rules[rid]["flows"]
        and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rules[rid]["key_exprs"])
        for rid in policy["rules"]
    )


def test_the_acl_covers_every_documented_key_for_its_writer_only():
    from swarm.certs import access_control
    from swarm.keys import KEYS

    acl = access_control(["r0", "r1"])
    identities = ["sim", "agent-r0", "agent-r1", "recorder", "monitor"]
    for doc in KEYS:
        key = doc.template.format(w="w", robot="r0", host="host-r0", i=3, j=4, name="monitor")
        writer = doc.direction.split(" ")[0]
        if doc.direction.startswith("agent host ->"):  # robot names ride in the payload
            message, writers = "put", []
        elif "(liveliness)" in doc.direction:
            message = "liveliness_token"
            writers = {"sim": ["sim"], "agent": ["agent-r0"], "observer": ["monitor"]}[writer]
        elif "(query)" in doc.direction:
            message, writers = (
                "query",
                ["agent-r0", "agent-r1"] if "exchange" in key else ["agent-r0"],
            )
        elif writer == "sim":
            message, writers = "put", ["sim"]
        else:
            assert writer == "agent", doc
            message, writers = "put", ["agent-r0"]
        for who in identities:
            assert allowed(acl, who, message, key) == (who in writers), (who, message, key)
    for key in ("swarm/w/exchange/all", "swarm/w/exchange/cell/3/4"):
        assert [w for w in identities if allowed(acl, w, "reply", key)] == ["agent-r0", "agent-r1"]
    geometry = "swarm/w/robot/r0/sonar/geometry"
    assert [w for w in identities if allowed(acl, w, "reply", geometry)] == ["sim"]


def test_swarm_certs_rejects_a_bad_robot_name_in_one_line(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "certs", str(tmp_path / "c"), "--robot", "r/0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and done.stderr.startswith("swarm: error:")
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
