"""Reach with the iCub's shipped chain schema from Python, and check it against the description.

    pip install . && python examples/python/reach.py
"""

import numpy as np

import bodyschema

body = bodyschema.Body("icub")  # right arm + torso, the shipped kinematic-chain schema
exact = bodyschema.Body("icub", chain="right_arm_torso", exact=True)
targets = exact.fk(exact.random_postures(1000, seed=1))[:, 0]  # (1000, 3) m, reachable
r = body.reach(targets)
miss = np.linalg.norm(r.true_point - targets, axis=1)
print(f"{body}: {r.reached.sum()} of {len(r)} reached; the true palm within 1 mm for "
      f"{(miss <= 1e-3).sum()}, median {np.median(miss) * 1e3:.4f} mm")

im = body.imagine([-0.30, 0.10, 0.05])
print(f"imagined: {len(im.t)} samples over {im.t[-1]:.1f} s, feasible: {im.feasible}")
