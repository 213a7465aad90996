"""bodyschema: a robot's learnt body schema, moved by the Passive Motion Paradigm.

numpy arrays in and out, SI units (m, rad), like Pinocchio and Robotics Toolbox::

    import bodyschema
    body = bodyschema.Body("icub", chain="right_arm_torso", exact=True)
    r = body.reach([[-0.30, 0.10, 0.05]])
    r.q, r.point, r.residual, r.reached

Bad arguments and files raise :class:`BodySchemaError` (a ``ValueError``) whose ``field``
names the argument, key or file at fault; unreadable files raise ``OSError``.
"""

from ._bodyschema import (
    Body,
    BodySchemaError,
    Dataset,
    Imagined,
    Looker,
    ReachResult,
    Schema,
    __version__,
    babble,
    read_targets,
    robots,
    train,
)

__all__ = [
    "Body",
    "BodySchemaError",
    "Dataset",
    "Imagined",
    "Looker",
    "ReachResult",
    "Schema",
    "__version__",
    "babble",
    "read_targets",
    "robots",
    "train",
]
