"""The package's fleet client against real `bodyschema serve` processes over Zenoh."""

import pathlib
import socket
import subprocess

import pytest

zenoh = pytest.importorskip("zenoh")

from bodyschema.client import Client, NoAnswer, Refused  # noqa: E402

BINARY = pathlib.Path(__file__).resolve().parents[2] / "target" / "release" / "bodyschema"


def free_endpoint():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def fleet():
    if not BINARY.exists():
        pytest.skip(f"{BINARY} is not built (cargo test --release --features service,... first)")
    prefix = f"bodyschema/py-fleet-{id(object())}"
    eps = [free_endpoint() for _ in range(2)]
    procs = [
        subprocess.Popen(
            [str(BINARY), "serve", "--exact", "--no-multicast", "--listen", ep, "--prefix", prefix],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for ep in eps
    ]
    try:
        yield prefix, eps, procs
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_the_client_spreads_queries_and_survives_a_killed_instance(fleet):
    prefix, eps, procs = fleet
    with Client(connect=eps, prefix=prefix, deadline_s=5.0, attempt_s=0.2) as c:
        c.wait_for(2, timeout_s=60)
        ids = c.instances()
        shares = {}
        for _ in range(200):
            a = c.ask("fk", {})
            assert "kinematics_mm" in a.reply
            shares[a.instance] = shares.get(a.instance, 0) + 1
        assert sorted(shares) == ids and all(80 <= n <= 120 for n in shares.values()), shares
        procs[0].kill()
        procs[0].wait()
        for _ in range(200):
            assert "kinematics_mm" in c.ask("fk", {}).reply
        with pytest.raises(Refused) as e:
            c.ask("fk", {"q_rad": [0.0]})
        assert e.value.field == "q_rad", e.value


def test_bad_settings_are_refused_naming_them():
    with pytest.raises(ValueError, match="prefix"):
        Client(prefix="bodyschema/*")
    with pytest.raises(ValueError, match="deadline_s"):
        Client(prefix="bodyschema/icub", deadline_s=0)
    assert issubclass(NoAnswer, RuntimeError)
    with pytest.raises(ValueError, match="not PEM"):
        Client(prefix="bodyschema/icub", tls=(__file__, __file__, __file__))
    with Client(prefix="bodyschema/icub") as c:
        with pytest.raises(ValueError, match="change"):
            c.observe([0.0], [[0.0, 0.0, 0.0]], change="teleport")
