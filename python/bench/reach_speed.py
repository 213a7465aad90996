"""How fast bodyschema reaches from Python, against the same batch from Rust and against
Robotics Toolbox's ik_LM and Pinocchio (CLIK) on the same targets.

    python python/bench/reach_speed.py [--targets 24000] [--repeat 3] [--ur5 1000] [--out JSON]

Part 1: the iCub (right arm and torso; the shipped chain schema, then the description), 24,000
targets from random postures: `Body.reach` from Python and `examples/reach_batch.rs` from Rust,
alternated in one run, medians compared. Part 2: the UR5 URDF (base_link → tool0), 1,000
targets: µs per reach of bodyschema from Python (one target per call, and batched), of
Robotics Toolbox's compiled ik_LM and of Pinocchio, when they are installed (baselines.py).
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import bodyschema

ROOT = pathlib.Path(__file__).resolve().parents[2]
UR5 = ROOT / "tests" / "fixtures" / "urdf" / "ur5.urdf"


def write_csv(path, targets):
    with open(path, "w") as f:
        f.write("x,y,z\n")
        for t in targets:
            f.write(",".join(repr(float(v)) for v in t) + "\n")


def rust_batch(csv, exact, repeat):
    exe = ROOT / "target" / "release" / "examples" / "reach_batch"
    subprocess.run(["cargo", "build", "--release", "--quiet", "--example", "reach_batch"],
                   cwd=ROOT, check=True)
    cmd = [str(exe), str(csv), "--repeat", str(repeat)] + (["--exact"] if exact else [])
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def part1(n, repeat):
    exact = bodyschema.Body("icub", chain="right_arm_torso", exact=True)
    targets = exact.fk(exact.random_postures(n, seed=7))[:, 0]
    rows = []
    with tempfile.TemporaryDirectory() as d:
        csv = pathlib.Path(d) / "targets.csv"
        write_csv(csv, targets)
        for knows, body in [("shipped chain schema", bodyschema.Body("icub")), ("exact", exact)]:
            py, rust = [], []
            for _ in range(repeat):
                t = time.perf_counter()
                r = body.reach(targets)
                py.append(time.perf_counter() - t)
                rust += rust_batch(csv, knows == "exact", 1)["seconds"]
            row = {
                "body": f"iCub right arm + torso, {knows}",
                "targets": n,
                "reached": int(r.reached.sum()),
                "python_s": float(np.median(py)),
                "rust_s": float(np.median(rust)),
            }
            row["ratio"] = row["python_s"] / row["rust_s"]
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def part2(n):
    body = bodyschema.Body(urdf=str(UR5), base="base_link", tip="tool0")
    targets = body.fk(body.random_postures(n, seed=3))[:, 0]
    q0 = body.start
    out = {"targets": n}
    one = []
    ok = 0
    for t in targets:
        s = time.perf_counter_ns()
        r = body.reach(t)
        one.append((time.perf_counter_ns() - s) / 1e3)
        ok += int(r.reached[0] and np.linalg.norm(r.true_point[0] - t) <= 1e-3)
    s = time.perf_counter()
    rb = body.reach(targets)
    batch_s = time.perf_counter() - s
    out["bodyschema"] = {
        "success_rate": ok / n,
        "us_per_reach_median": float(np.median(one)),
        "us_per_reach_mean": float(np.mean(one)),
        "batch_us_per_reach": batch_s / n * 1e6,
        "batch_reached": int(rb.reached.sum()),
    }
    print(json.dumps({"bodyschema (Python)": out["bodyschema"]}), flush=True)
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    try:
        import baselines
    except ImportError as e:
        print(f"baselines unavailable: {e}", file=sys.stderr)
        return out
    for name, fn in [("rtb_ik_LM", "rtb_reach"), ("pinocchio_clik", "pin_reach")]:
        try:
            res = getattr(baselines, fn)(str(UR5), "base_link", "tool0", targets, q0)
        except ImportError as e:
            print(f"{name} unavailable: {e}", file=sys.stderr)
            continue
        out[name] = res
        print(json.dumps({name: {k: res[k] for k in ("success_rate", "us_per_reach_median",
                                                      "us_per_reach_mean")}}), flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--targets", type=int, default=24000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--ur5", type=int, default=1000)
    ap.add_argument("--out", help="write the results here (JSON)")
    a = ap.parse_args()
    res = {"cores": os.cpu_count(), "icub": part1(a.targets, a.repeat), "ur5": part2(a.ur5)}
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
