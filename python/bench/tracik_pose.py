"""TRAC-IK (PyPI `pytracik`) as a worker for `bodyschema report pose-precision`.

It reads requests on stdin, one a line, and answers each on stdout, one line each:

- `ik x y z qw qx qy qz q0 ... qn`: the pose (m, quaternion) and the seed posture (rad); the
  answer is `ok T q0 ... qn` or `fail T`, T the wall time of the one `ik` call (µs);
- `fk q0 ... qn`: the tip's pose by TRAC-IK's own model (KDL from the URDF), as
  `x y z qw qx qy qz`, so the caller can check that both solvers see one robot.

The first line it writes is `ready N` (N joints). It pins itself to `--core` when given.
"""

import argparse
import os
import sys
import time

import numpy as np
import pytracik


def quaternion(r):
    """A rotation matrix's unit quaternion (w, x, y, z), by the largest diagonal term."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        return (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    v = [0.0, 0.0, 0.0]
    v[i] = 0.25 * s
    v[j] = (r[j, i] + r[i, j]) / s
    v[k] = (r[k, i] + r[i, k]) / s
    return ((r[k, j] - r[j, k]) / s, v[0], v[1], v[2])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--urdf", required=True, help="the URDF file")
    ap.add_argument("--base", required=True)
    ap.add_argument("--tip", required=True)
    ap.add_argument("--timeout", type=float, default=0.005, help="s (TRAC-IK's default 5 ms)")
    ap.add_argument("--eps", type=float, default=1e-5, help="TRAC-IK's default 1e-5")
    ap.add_argument("--core", type=int, default=None, help="pin to this core")
    a = ap.parse_args()
    if a.core is not None:
        os.sched_setaffinity(0, {a.core})
    with open(a.urdf) as f:
        urdf = f.read()
    ik = pytracik.TRAC_IK(a.base, a.tip, urdf, a.timeout, a.eps, pytracik.SolveType.Speed)
    n = pytracik.get_num_joints(ik)
    out = sys.stdout
    out.write(f"ready {n}\n")
    out.flush()
    for line in sys.stdin:
        w = line.split()
        if not w:
            continue
        if w[0] == "ik":
            v = [float(x) for x in w[1:]]
            x, y, z, qw, qx, qy, qz = v[:7]
            seed = np.array(v[7:], dtype=float)
            t0 = time.perf_counter()
            r = pytracik.ik(ik, seed, x, y, z, qx, qy, qz, qw)
            us = (time.perf_counter() - t0) * 1e6
            if r[0] > 0:
                out.write(f"ok {us:.3f} " + " ".join(repr(float(q)) for q in r[1:]) + "\n")
            else:
                out.write(f"fail {us:.3f}\n")
        elif w[0] == "fk":
            f = pytracik.fk(ik, np.array([float(x) for x in w[1:]], dtype=float))
            q = quaternion(f[:3, :3])
            out.write(" ".join(repr(float(v)) for v in [f[0, 3], f[1, 3], f[2, 3], *q]) + "\n")
        else:
            out.write(f"error unknown request '{w[0]}'\n")
        out.flush()


if __name__ == "__main__":
    main()
