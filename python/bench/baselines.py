#!/usr/bin/env python3
"""Position-only inverse-kinematics baselines on a URDF arm.

Two reference solvers, each timed per target with ``time.perf_counter_ns``
(model loading, target preparation and the success check are outside the
timed region; restarts are inside it):

* ``rtb_reach`` -- Robotics Toolbox for Python, the compiled C++
  Levenberg-Marquardt solver ``ETS.ik_LM`` on the base->tip ETS of a robot
  read from the URDF, with a position-only error mask ``[1, 1, 1, 0, 0, 0]``.
* ``pin_reach`` -- Pinocchio, a closed-loop damped-least-squares (CLIK)
  iteration on the position rows of the frame Jacobian, with joint-limit
  clipping and seeded random restarts.  Pinocchio has no IK solver of its
  own; this is the textbook loop its documentation describes, written here.

Both return ``dict(success_rate, us_per_reach_median, us_per_reach_mean, n)``
plus a few extra diagnostic keys.  Success always means: the final joint
vector is within the joint limits and the tip position, recomputed by the
library's own forward kinematics, is within ``tol_m`` of the target.

Usage::

    python python/bench/baselines.py --urdf PATH --base LINK --tip LINK \
        (--targets FILE.csv | --random N) [--out JSON]

A targets CSV has a header ``x,y,z`` (metres, in the base-link frame).
With ``--random N``, N joint postures are drawn uniformly within the limits
(seeded numpy) and their tip positions (Pinocchio FK) become the targets.
q0 is the middle of the joint limits.  One JSON line per library goes to
stdout; ``--out`` also writes everything (with metadata) to a JSON file.

Only numpy is imported at module level; roboticstoolbox/spatialmath and
pinocchio are imported by the function that needs them.
"""

from __future__ import annotations

import argparse
import csv
import copy
import ctypes
import gc
import json
import os
import platform
import sys
import time

import numpy as np

POSITION_MASK = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------


def _summary(times_ns, ok, errs, extra=None):
    t_us = np.asarray(times_ns, dtype=np.float64) / 1e3
    ok = np.asarray(ok, dtype=bool)
    errs = np.asarray(errs, dtype=np.float64)
    n = int(ok.size)
    out = {
        "success_rate": float(ok.mean()) if n else float("nan"),
        "us_per_reach_median": float(np.median(t_us)) if n else float("nan"),
        "us_per_reach_mean": float(np.mean(t_us)) if n else float("nan"),
        "n": n,
        # diagnostics (timings cover every target, solved or not)
        "n_success": int(ok.sum()),
        "us_per_reach_p95": float(np.percentile(t_us, 95)) if n else float("nan"),
        "us_per_reach_max": float(np.max(t_us)) if n else float("nan"),
        "us_per_reach_median_success": (
            float(np.median(t_us[ok])) if ok.any() else float("nan")
        ),
        "pos_err_max_success_m": float(np.max(errs[ok])) if ok.any() else float("nan"),
    }
    if extra:
        out.update(extra)
    return out


def _as_targets(targets_m):
    t = np.asarray(targets_m, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"targets_m must have shape (N, 3), got {t.shape}")
    return t


def _within(q, lo, hi, eps=1e-12):
    return bool(np.all(q >= lo - eps) and np.all(q <= hi + eps))


def _seed_c_rand(seed):
    """Seed the C library's rand().

    RTB's compiled solver draws its restart postures with Eigen's
    ``VectorX::Random``, which calls ``std::rand()``; seeding libc makes the
    restarts (and so the whole run) repeatable.  Returns False if libc could
    not be reached (then restarts are not reproducible).
    """
    try:
        libc = ctypes.CDLL(None)
        libc.srand(ctypes.c_uint(int(seed) & 0xFFFFFFFF))
        return True
    except (OSError, AttributeError):
        return False


# --------------------------------------------------------------------------
# Robotics Toolbox for Python
# --------------------------------------------------------------------------


def _rtb_load(urdf_path, base_link, tip_link):
    import roboticstoolbox as rtb

    path = os.path.abspath(urdf_path)
    try:
        # 1.5.x: Robot.URDF() is deprecated in favour of URDF_read().
        from roboticstoolbox.models.URDF.URDFRobot import URDF_read

        elinks, name, _ = URDF_read(path)
        robot = rtb.Robot(elinks, name=name)
    except ImportError:  # older releases
        robot = rtb.Robot.URDF(path)
    # Not robot.ets(start=base, end=tip): that sequence begins with the start
    # link's own ETS (parent -> base, joint included), so for a base that is
    # not the URDF root it has one joint too many.  Compose the links strictly
    # below the base instead.
    links = robot.link_dict
    for name in (base_link, tip_link):
        if name not in links:
            raise ValueError(f"no link named {name!r} in the URDF model")
    base, link, path_links = links[base_link], links[tip_link], []
    while link is not base:
        if link is None:
            raise ValueError(f"{base_link!r} is not an ancestor of {tip_link!r}")
        path_links.append(link)
        link = link.parent
    # Each joint keeps its whole-robot jindex when links' sequences are
    # joined, and the compiled solver addresses q by jindex: renumber the
    # chain's joints 0..n-1 (on copies) so that q is the chain's own vector.
    parts, j = [], 0
    for link in reversed(path_links):
        for et in link.ets:
            et = copy.deepcopy(et)
            if et.isjoint:
                et.jindex = j
                j += 1
            parts.append(et)
    ets = rtb.ETS(parts)
    if ets.n == 0:
        raise ValueError(f"no joint between {base_link!r} and {tip_link!r}")
    return robot, ets


def rtb_reach(urdf_path, base_link, tip_link, targets_m, q0, tol_m=1e-3,
              restarts=10, seed=1, ilimit=30):
    """Position-only IK with RTB's compiled ``ETS.ik_LM`` (Chan's LM).

    ``ik_LM`` stops when E = 0.5 * e^T We e < tol, so with the position mask
    tol = 0.5 * tol_m**2 means |position error| < tol_m.  ``slimit`` counts
    searches including the first one from q0, so slimit = restarts + 1.
    """
    from spatialmath import SE3

    targets = _as_targets(targets_m)
    _, ets = _rtb_load(urdf_path, base_link, tip_link)
    lo = np.asarray(ets.qlim[0], dtype=np.float64)
    hi = np.asarray(ets.qlim[1], dtype=np.float64)
    q0 = np.asarray(q0, dtype=np.float64).reshape(-1)
    if q0.size != ets.n:
        raise ValueError(f"q0 has {q0.size} entries, the {base_link}->{tip_link} chain has {ets.n} joints")

    tol_E = 0.5 * tol_m * tol_m
    slimit = int(restarts) + 1
    mask = POSITION_MASK.copy()
    tep = [SE3.Trans(*p) for p in targets]  # target preparation, untimed

    # warm-up (untimed), then seed the C RNG used for restarts
    if tep:
        ets.ik_LM(tep[0], q0=q0, ilimit=ilimit, slimit=slimit, tol=tol_E, mask=mask)
    seeded = _seed_c_rand(seed)

    times, ok, errs, searches, iters = [], [], [], [], []
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for T, p in zip(tep, targets):
            t0 = time.perf_counter_ns()
            sol = ets.ik_LM(T, q0=q0, ilimit=ilimit, slimit=slimit, tol=tol_E,
                            mask=mask, joint_limits=True)
            t1 = time.perf_counter_ns()
            times.append(t1 - t0)
            q = np.asarray(sol.q, dtype=np.float64)
            err = float(np.linalg.norm(ets.fkine(q).t - p))
            errs.append(err)
            ok.append(bool(sol.success) and err <= tol_m and _within(q, lo, hi))
            searches.append(int(sol.searches))
            iters.append(int(sol.iterations))
    finally:
        if gc_was:
            gc.enable()
    return _summary(times, ok, errs, {
        "searches_mean": float(np.mean(searches)) if searches else float("nan"),
        "iterations_mean": float(np.mean(iters)) if iters else float("nan"),
        "ilimit": int(ilimit),
        "slimit": slimit,
        "restarts_seeded": seeded,
    })


# --------------------------------------------------------------------------
# Pinocchio CLIK
# --------------------------------------------------------------------------


def _pin_frame_id(pin, model, name):
    if model.existFrame(name, pin.FrameType.BODY):
        return model.getFrameId(name, pin.FrameType.BODY)
    if model.existFrame(name):
        return model.getFrameId(name)
    raise ValueError(f"no frame named {name!r} in the URDF model")


def _pin_load(urdf_path, base_link, tip_link):
    """Model reduced to the joints of the base->tip chain (others locked at
    the neutral posture), the tip frame id, the fixed world->base placement,
    and the chain's joint limits."""
    import pinocchio as pin

    full = pin.buildModelFromUrdf(os.path.abspath(urdf_path))
    base_j = full.frames[_pin_frame_id(pin, full, base_link)].parentJoint
    tip_j = full.frames[_pin_frame_id(pin, full, tip_link)].parentJoint
    chain = []
    j = tip_j
    while j != base_j:
        if j == 0:
            raise ValueError(f"{base_link!r} is not an ancestor of {tip_link!r}")
        chain.append(j)
        j = full.parents[j]
    for j in chain:
        if full.joints[j].nq != 1 or full.joints[j].nv != 1:
            raise ValueError(
                f"joint {full.names[j]!r} is not a 1-DoF revolute/prismatic joint "
                "(continuous joints are not supported)")
    lock = [j for j in range(1, full.njoints) if j not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    data = model.createData()
    fid = _pin_frame_id(pin, model, tip_link)
    bid = _pin_frame_id(pin, model, base_link)
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    oMb = data.oMf[bid].copy()  # constant: no chain joint moves the base
    lo = np.array(model.lowerPositionLimit, dtype=np.float64)
    hi = np.array(model.upperPositionLimit, dtype=np.float64)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("joint limits must be finite for random restarts")
    return pin, model, data, fid, oMb, lo, hi


def _solve3_spd(a, b):
    """x = A^-1 b for a 3x3 matrix A (here J J^T + lambda I) by cofactors.

    Plain float arithmetic: on numpy 2.x a 3x3 ``np.linalg.solve`` costs
    ~17 us of call overhead, which would dominate the whole iteration.
    """
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a.tolist()
    b0, b1, b2 = b.tolist()
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    c10 = a02 * a21 - a01 * a22
    c11 = a00 * a22 - a02 * a20
    c12 = a01 * a20 - a00 * a21
    c20 = a01 * a12 - a02 * a11
    c21 = a02 * a10 - a00 * a12
    c22 = a00 * a11 - a01 * a10
    return np.array((
        (c00 * b0 + c10 * b1 + c20 * b2) / det,
        (c01 * b0 + c11 * b1 + c21 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
    ))


def _clik(pin, model, data, fid, target_w, q, lo, hi, tol_m, damping, step, max_iter):
    """Damped-least-squares CLIK on the position rows, joint limits clipped.

    Each iteration: e = p(q) - p*, J = position rows of the frame Jacobian in
    the LOCAL_WORLD_ALIGNED frame, v = -J^T (J J^T + damping I)^-1 e,
    q <- clip(q + step * v, lo, hi).  (For 1-DoF joints pin.integrate is
    plain addition.)  Returns (converged, q, iterations, error).
    """
    tol2 = tol_m * tol_m
    lam = np.eye(3) * damping
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    err = None
    for it in range(max_iter + 1):
        pin.framesForwardKinematics(model, data, q)
        err = data.oMf[fid].translation - target_w
        if float(err @ err) <= tol2:
            return True, q, it, err
        if it == max_iter:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, lwa)[:3]
        v = J.T @ _solve3_spd(J @ J.T + lam, err)
        q = np.minimum(np.maximum(q - step * v, lo), hi)
    return False, q, max_iter, err


def pin_reach(urdf_path, base_link, tip_link, targets_m, q0, tol_m=1e-3,
              restarts=10, seed=1, damping=1e-6, step=0.5, max_iter=200):
    """Position-only IK with a Pinocchio CLIK loop and seeded random restarts.

    The first attempt starts at q0; on failure up to ``restarts`` further
    attempts start from postures drawn uniformly within the joint limits
    (numpy Generator seeded with ``seed``, one stream for the whole run).
    Targets are in the base-link frame.
    """
    targets = _as_targets(targets_m)
    pin, model, data, fid, oMb, lo, hi = _pin_load(urdf_path, base_link, tip_link)
    q0 = np.asarray(q0, dtype=np.float64).reshape(-1)
    if q0.size != model.nq:
        raise ValueError(f"q0 has {q0.size} entries, the {base_link}->{tip_link} chain has {model.nq} joints")
    q0 = np.minimum(np.maximum(q0, lo), hi)
    # base frame -> world frame, once (untimed): the solver works in world.
    R, t = np.array(oMb.rotation), np.array(oMb.translation)
    targets_w = targets @ R.T + t

    if len(targets_w):  # warm-up (untimed)
        _clik(pin, model, data, fid, targets_w[0], q0.copy(), lo, hi, tol_m, damping, step, max_iter)
    rng = np.random.default_rng(seed)

    times, ok, errs, attempts, iters = [], [], [], [], []
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for p in targets_w:
            t0 = time.perf_counter_ns()
            q = q0
            n_it = 0
            for attempt in range(int(restarts) + 1):
                if attempt:
                    q = rng.uniform(lo, hi)
                conv, q, k, _ = _clik(pin, model, data, fid, p, q, lo, hi, tol_m,
                                      damping, step, max_iter)
                n_it += k
                if conv:
                    break
            t1 = time.perf_counter_ns()
            times.append(t1 - t0)
            pin.framesForwardKinematics(model, data, q)
            err = float(np.linalg.norm(data.oMf[fid].translation - p))
            errs.append(err)
            ok.append(err <= tol_m and _within(q, lo, hi))
            attempts.append(attempt + 1)
            iters.append(n_it)
    finally:
        if gc_was:
            gc.enable()
    return _summary(times, ok, errs, {
        "searches_mean": float(np.mean(attempts)) if attempts else float("nan"),
        "iterations_mean": float(np.mean(iters)) if iters else float("nan"),
        "damping": damping,
        "step": step,
        "max_iter": int(max_iter),
    })


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------


def read_targets_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty file")
    header = [h.strip().lower() for h in rows[0]]
    try:
        cols = [header.index(c) for c in ("x", "y", "z")]
    except ValueError:
        raise ValueError(f"{path}: header must name columns x,y,z (got {rows[0]})")
    pts = [[float(r[c]) for c in cols] for r in rows[1:] if r and any(s.strip() for s in r)]
    return np.array(pts, dtype=np.float64).reshape(-1, 3)


def write_targets_csv(path, targets):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x", "y", "z"])
        for p in targets:
            w.writerow([repr(float(v)) for v in p])


def _random_targets(urdf, base, tip, n, seed):
    """n postures uniform within the limits -> tip positions in the base frame."""
    pin, model, data, fid, oMb, lo, hi = _pin_load(urdf, base, tip)
    rng = np.random.default_rng(seed)
    qs = rng.uniform(lo, hi, size=(n, model.nq))
    out = np.empty((n, 3))
    for i, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        out[i] = oMb.actInv(data.oMf[fid]).translation
    return qs, out


def _fk_crosscheck(urdf, base, tip, qs):
    """Largest RTB-vs-Pinocchio tip-position disagreement over postures qs."""
    pin, model, data, fid, oMb, _, _ = _pin_load(urdf, base, tip)
    _, ets = _rtb_load(urdf, base, tip)
    worst = 0.0
    for q in qs:
        pin.framesForwardKinematics(model, data, q)
        p_pin = oMb.actInv(data.oMf[fid]).translation
        worst = max(worst, float(np.linalg.norm(ets.fkine(q).t - p_pin)))
    return worst


def _versions():
    from importlib import metadata

    v = {"python": platform.python_version(), "machine": platform.machine()}
    for dist in ("numpy", "roboticstoolbox-python", "spatialmath-python", "pin"):
        try:
            v[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            v[dist] = None
    return v


def main(argv=None):
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--urdf", default=os.path.join(repo, "tests", "fixtures", "urdf", "ur5.urdf"))
    ap.add_argument("--base", default="base_link")
    ap.add_argument("--tip", default="tool0")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--targets", metavar="FILE.csv", help="CSV with header x,y,z (metres)")
    src.add_argument("--random", type=int, metavar="N", help="N random reachable targets (default 1000)")
    ap.add_argument("--out", metavar="JSON", help="write all results and metadata here")
    ap.add_argument("--save-targets", metavar="FILE.csv", help="write the targets used as CSV")
    ap.add_argument("--tol", type=float, default=1e-3, help="position tolerance, metres")
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1, help="seed of both solvers' restarts")
    ap.add_argument("--target-seed", type=int, default=0, help="seed of --random postures")
    ap.add_argument("--libs", default="rtb,pin", help="comma list of rtb,pin")
    ap.add_argument("--pin-step", type=float, default=0.5)
    ap.add_argument("--pin-damping", type=float, default=1e-6)
    ap.add_argument("--pin-max-iter", type=int, default=200)
    ap.add_argument("--rtb-ilimit", type=int, default=30)
    a = ap.parse_args(argv)

    libs = [s.strip() for s in a.libs.split(",") if s.strip()]
    for lib in libs:
        if lib not in ("rtb", "pin"):
            ap.error(f"unknown library {lib!r}")

    # joint limits (and dof) of the base->tip chain, from Pinocchio's parse
    _, model, _, _, _, lo, hi = _pin_load(a.urdf, a.base, a.tip)
    q0 = 0.5 * (lo + hi)
    fk_check = None
    if a.targets:
        targets = read_targets_csv(a.targets)
        source = {"targets_csv": os.path.abspath(a.targets)}
    else:
        n = a.random if a.random is not None else 1000
        qs, targets = _random_targets(a.urdf, a.base, a.tip, n, a.target_seed)
        source = {"random": n, "target_seed": a.target_seed}
        if "rtb" in libs:
            fk_check = _fk_crosscheck(a.urdf, a.base, a.tip, qs)
    if a.save_targets:
        write_targets_csv(a.save_targets, targets)

    common = {
        "urdf": os.path.abspath(a.urdf), "base": a.base, "tip": a.tip,
        "dof": int(model.nq), "tol_m": a.tol, "restarts": a.restarts,
        "seed": a.seed, **source,
    }
    results = {}
    for lib in libs:
        if lib == "rtb":
            r = rtb_reach(a.urdf, a.base, a.tip, targets, q0, tol_m=a.tol,
                          restarts=a.restarts, seed=a.seed, ilimit=a.rtb_ilimit)
            r = {"library": "roboticstoolbox ik_LM (C++)", **r}
        else:
            r = pin_reach(a.urdf, a.base, a.tip, targets, q0, tol_m=a.tol,
                          restarts=a.restarts, seed=a.seed, damping=a.pin_damping,
                          step=a.pin_step, max_iter=a.pin_max_iter)
            r = {"library": "pinocchio CLIK (python)", **r}
        results[lib] = r
        print(json.dumps({**r, **common}), flush=True)

    if a.out:
        doc = {"settings": common, "q0": q0.tolist(), "versions": _versions(),
               "fk_max_disagreement_rtb_vs_pin_m": fk_check, "results": results}
        with open(a.out, "w") as f:
            json.dump(doc, f, indent=2)
            f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
