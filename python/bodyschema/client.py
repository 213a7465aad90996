"""A client of one robot's fleet of `bodyschema serve` instances, over Zenoh.

Needs the Zenoh Python package (``pip install eclipse-zenoh``). The same rules as the library's
``bodyschema::service::client``: the instances alive are known from their liveliness tokens
(``<prefix>/instances/<id>``); queries go to each live instance in turn, on its own keys
(``<prefix>/instances/<id>/<kind>``); one that an instance does not answer within the attempt's
time goes to another, until the call's deadline. A query that changes the world (a reach with
``execute``) is sent again only where the instance said it did not run it (busy, shutting down).
Observations carry an id, and each instance takes an id once.

    from bodyschema.client import Client
    with Client(connect=["tcp/127.0.0.1:7447"], prefix="bodyschema/icub") as c:
        c.wait_for(1)
        reply = c.ask("fk", {"position_rad": [0.0] * 17})
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from dataclasses import dataclass
from typing import Any, Optional, Sequence


class NoAnswer(RuntimeError):
    """No instance answered within the deadline, or a state-changing query went unanswered."""


class Refused(RuntimeError):
    """An instance refused the request: ``field`` names what is wrong, ``message`` why."""

    def __init__(self, reply: dict, instance: str):
        self.reply = reply
        self.field = reply.get("field", "request")
        self.message = reply.get("message", "")
        self.instance = instance
        super().__init__(f"{reply.get('request', '?')}: {self.field}: {self.message}")


@dataclass
class Answer:
    """A query's reply (JSON, decoded), the instance that answered and how many were asked."""

    reply: Any
    instance: str
    attempts: int


class Client:
    """A client of the services under ``prefix`` (``bodyschema/<robot>`` by default)."""

    def __init__(
        self,
        connect: Sequence[str] = (),
        prefix: str = "bodyschema/icub",
        deadline_s: float = 2.0,
        attempt_s: float = 0.25,
        config: Optional[Any] = None,
        tls: Optional[tuple[str, str, str]] = None,
    ):
        """``tls``: (root CA, certificate, private key) PEM paths, for a service run with trust
        (``serve --tls-root-ca``): this client shows the certificate over mutual TLS, and the
        service's access control decides by its common name what it may do."""
        import zenoh

        if not prefix or prefix.startswith("/") or prefix.endswith("/") or any(
            c in prefix for c in "*$?#"
        ):
            raise ValueError(f"prefix {prefix!r}: give plain chunks like bodyschema/icub")
        for name, v in (("deadline_s", deadline_s), ("attempt_s", attempt_s)):
            if not (isinstance(v, (int, float)) and 0 < v <= 3600):
                raise ValueError(f"{name} = {v!r} is not in (0, 3600] s")
        self.prefix = prefix
        self.deadline_s = float(deadline_s)
        self.attempt_s = float(attempt_s)
        if config is None:
            config = zenoh.Config()
            config.insert_json5("mode", '"peer"')
            if connect:
                config.insert_json5("connect/endpoints", json.dumps(list(connect)))
                config.insert_json5("scouting/multicast/enabled", "false")
        if tls is not None:
            ca, cert, key = (str(f) for f in tls)
            for f in (ca, cert, key):
                with open(f, encoding="utf-8") as pem:
                    if "-----BEGIN " not in pem.read():
                        raise ValueError(f"TLS file {f}: not PEM")
            t = "transport/link/tls"
            for k, v in (("root_ca_certificate", ca), ("listen_certificate", cert),
                         ("listen_private_key", key), ("connect_certificate", cert),
                         ("connect_private_key", key)):
                config.insert_json5(f"{t}/{k}", json.dumps(v))
            config.insert_json5(f"{t}/enable_mtls", "true")
        self._zenoh = zenoh
        self._session = zenoh.open(config)
        self._live: set[str] = set()
        self._lock = threading.Lock()
        self._turn = itertools.count()
        self._ids = itertools.count()
        self._watch = self._session.liveliness().declare_subscriber(
            f"{prefix}/instances/*", self._on_token, history=True
        )

    def _on_token(self, sample) -> None:
        iid = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == self._zenoh.SampleKind.PUT:
                self._live.add(iid)
            else:
                self._live.discard(iid)

    def instances(self) -> list[str]:
        """The instances alive now, by id."""
        with self._lock:
            return sorted(self._live)

    def wait_for(self, n: int = 1, timeout_s: float = 10.0) -> None:
        """Waits until at least ``n`` instances are alive."""
        until = time.monotonic() + timeout_s
        while len(self.instances()) < n:
            if time.monotonic() >= until:
                raise NoAnswer(
                    f"{len(self.instances())} of {n} instances of {self.prefix} alive "
                    f"after {timeout_s} s"
                )
            time.sleep(0.005)

    def _pick(self, failed: set[str]) -> Optional[str]:
        with self._lock:
            live = sorted(self._live)
        if not live:
            return None
        if all(i in failed for i in live):
            failed.clear()
        open_ = [i for i in live if i not in failed]
        return open_[next(self._turn) % len(open_)]

    def ask(self, kind: str, request: Any = None, idempotent: bool = True) -> Answer:
        """Asks ``kind`` (reach, imagine, fk, info, schema); raises Refused or NoAnswer."""
        payload = json.dumps(request if request is not None else {})
        until = time.monotonic() + self.deadline_s
        failed: set[str] = set()
        attempts = 0
        while True:
            now = time.monotonic()
            if now >= until:
                raise NoAnswer(
                    f"{kind}: no instance of {self.prefix} answered within "
                    f"{self.deadline_s} s ({attempts} asked)"
                )
            iid = self._pick(failed)
            if iid is None:
                time.sleep(0.002)
                continue
            attempts += 1
            wait = min(self.attempt_s, until - now)
            reply = None
            for r in self._session.get(
                f"{self.prefix}/instances/{iid}/{kind}", payload=payload, timeout=wait
            ):
                reply = r
                break
            if reply is None:
                if not idempotent:
                    raise NoAnswer(
                        f"{kind}: instance {iid} of {self.prefix} gave no answer within "
                        f"{wait:.3f} s; not sent again, since it may have run"
                    )
                failed.add(iid)
                continue
            if reply.ok is not None:
                return Answer(json.loads(reply.ok.payload.to_string()), iid, attempts)
            err = json.loads(reply.err.payload.to_string())
            if err.get("busy") or err.get("cancelled"):
                failed.add(iid)
                continue
            raise Refused(err, iid)

    def reach(self, request: dict) -> Answer:
        """A reach; one with ``execute`` is not sent twice."""
        return self.ask("reach", request, idempotent=not request.get("execute", False))

    def execute(self, request: dict) -> Answer:
        """A reach whose motion is executed, on ``<prefix>/execute`` (the only way under trust,
        for writers only); never sent twice."""
        return self.ask("execute", request, idempotent=False)

    def observe(self, joints: Sequence[float], seen_m: Sequence[Sequence[float]], id: Optional[str] = None,
                change: Optional[str] = None) -> str:
        """Publishes one observation to every instance; returns its id. ``change``: ``"tool"`` or
        ``"any"`` when the body just changed (a grasp): an unannounced large change is
        quarantined."""
        if id is None:
            id = f"{self._session.zid()}-{next(self._ids)}"
        if change not in (None, "tool", "any"):
            raise ValueError(f"change {change!r}: give 'tool', 'any' or None")
        obs = {"joints": list(map(float, joints)), "seen_m": [list(map(float, p)) for p in seen_m], "id": id}
        if change is not None:
            obs["change"] = change
        self._session.put(f"{self.prefix}/observations", json.dumps(obs))
        return id

    def close(self) -> None:
        self._watch.undeclare()
        self._session.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
