#!/usr/bin/env python3
"""A client of `bodyschema serve`, over Zenoh (pip install eclipse-zenoh).

Start the service, then run this client:

    bodyschema serve --listen tcp/127.0.0.1:7447 --no-multicast
    python3 examples/python/bodyschema_client.py --connect tcp/127.0.0.1:7447

It asks for the robot's description, sets the current posture as a joint server would, reaches
and streams the motion, imagines which arm can take a target, shows an error reply, and times
reach queries. Messages are JSON; their schema is protocol/bodyschema-service.schema.json.
"""

import argparse
import json
import statistics
import sys
import threading
import time

import zenoh


def ask(session, key, request=None, timeout=10.0):
    """One query; returns (reply dict, None) or (None, error dict)."""
    payload = json.dumps(request if request is not None else {})
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_string()), None
        return None, json.loads(reply.err.payload.to_string())
    return None, {"field": "request", "message": "no reply (is the service running?)"}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the service's endpoint")
    ap.add_argument("--prefix", default="bodyschema/icub")
    ap.add_argument("--queries", type=int, default=1000, help="reach queries to time")
    args = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    p = args.prefix
    with zenoh.open(conf) as session:
        info = None
        for _ in range(100):  # the connection takes a moment
            info, err = ask(session, f"{p}/info", timeout=1.0)
            if info:
                break
            time.sleep(0.05)
        if not info:
            sys.exit(f"no service on {p}/info at {args.connect}")
        names = [j["name"] for j in info["joints"]]
        print(f"{info['robot']}: {len(names)} joints, body {info['body']}, points {info['points']}")

        # The joint server's report: the torso pitched forward a little.
        session.put(f"{p}/joint_states", json.dumps({"name": ["torso_pitch"], "position_rad": [0.05]}))
        time.sleep(0.2)

        # The command stream of executed motions.
        samples = []
        done = threading.Event()

        def on_sample(sample):
            s = json.loads(sample.payload.to_string())
            samples.append(s)
            if s["last"]:
                done.set()

        sub = session.declare_subscriber(f"{p}/trajectory", on_sample)
        time.sleep(0.2)
        target = [-300.0, 60.0, 20.0]
        reach, err = ask(session, f"{p}/reach",
                         {"targets": {"r_palm": target}, "tau_s": 0.5, "execute": True})
        if err:
            sys.exit(f"reach refused: {err}")
        print(f"reach {target}: {reach['verdict']}, residual {reach['residual_mm']:.4f} mm, "
              f"predicted {['%.1f' % v for v in reach['predicted_mm']['r_palm']]}, "
              f"by the kinematics {['%.1f' % v for v in reach['kinematics_mm']['r_palm']]}, "
              f"start: {reach['start']}, {reach['time_us']:.0f} µs")
        done.wait(5.0)
        print(f"  streamed motion {reach['motion']}: {len(samples)} samples over "
              f"{samples[-1]['t_s'] if samples else 0:.2f} s")
        sub.undeclare()

        im, _ = ask(session, f"{p}/imagine", {"target_mm": [-200.0, -330.0, 20.0]})
        for o in im["options"]:
            print(f"  imagine {'+'.join(o['chains']):<22} {o['verdict']:<13} {o['residual_mm']:8.2f} mm")
        print(f"  reachable: {im['reachable']}, plan: option {im['plan']}")

        _, err = ask(session, f"{p}/reach", {"targets": {"r_palm": [1e300, 0, 0]}})
        print(f"  a bad request: field {err['field']!r}: {err['message']}")

        lat = []
        for i in range(args.queries):
            t = [target[0] + (i % 10) * 3.0, target[1], target[2]]
            t0 = time.perf_counter()
            r, err = ask(session, f"{p}/reach", {"targets": {"r_palm": t}})
            lat.append((time.perf_counter() - t0) * 1e3)
            if err:
                sys.exit(f"reach refused: {err}")
        lat.sort()
        print(f"{args.queries} reach queries from Python: p50 {statistics.median(lat):.3f} ms, "
              f"p99 {lat[int(0.99 * (len(lat) - 1))]:.3f} ms")


if __name__ == "__main__":
    main()
