"""Type stubs of the compiled module. Units are SI: metres and radians (m for a prismatic joint)."""

from collections.abc import Callable, Sequence
from os import PathLike
from typing import Any, List, Literal, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
F64 = npt.NDArray[np.float64]
Path = Union[str, PathLike[str]]

class BodySchemaError(ValueError):
    """A bad argument or file. ``field`` names the argument, key or file at fault;
    ``joint`` (when present) the joint whose value is wrong."""

    field: str
    joint: str

class ReachResult:
    """Reaches' outcomes, one row per target."""

    q: F64
    """(N, dof) final postures."""
    point: F64
    """(N, 3) where the body model puts the reaching point (m)."""
    true_point: F64
    """(N, 3) where the description puts it (m)."""
    residual: F64
    """(N,) the body model's distance from the goal at the end (m)."""
    reached: npt.NDArray[np.bool_]
    """(N,) the goal reached in the body model."""
    verdict: list[Literal["reached", "out_of_reach"]]
    restarts: npt.NDArray[np.uint64]
    """(N,) imagined restarts each reach took."""
    steps: npt.NDArray[np.uint64]
    """(N,) relaxation steps of the kept relaxation."""
    orientation_error: Optional[F64]
    """Pose goals: (N,) orientation error by the body model (rad)."""
    true_orientation_error: Optional[F64]
    """Pose goals: (N,) orientation error by the description (rad)."""
    expected_error: Optional[F64]
    """With a schema's posterior: (N,) the error it expects of the reaching point at each end,
    1σ (m); None without one (an MLP, the exact body)."""
    expected_error_95: Optional[F64]
    """With a posterior: (N,) the 95 % radius of that error (m)."""
    unsure: Optional[npt.NDArray[np.bool_]]
    """With a posterior: (N,) the 95 % radius beyond the reach tolerance, or the point moving
    with numbers no look identified. A reached goal that is unsure is still reached."""
    def __len__(self) -> int: ...

class Imagined:
    """An imagined reach: the body does not move."""

    result: ReachResult
    t: F64
    """(T,) sample times (s)."""
    q: F64
    """(T, dof) postures."""
    points: F64
    """(T, points, 3) every point by the body model (m)."""
    trusted: bool
    """The target lies where the body model is trusted (a schema's training volume)."""
    feasible: bool
    """Reached and trusted: a plan to act on."""

class Schema:
    """A learnt body schema (kinematic chain, the paper's MLP, or hybrid)."""

    @staticmethod
    def load(path: Path) -> Schema: ...
    def save(self, path: Path) -> None: ...
    @property
    def kind(self) -> Literal["mlp", "chain", "hybrid"]: ...
    @property
    def robot(self) -> str: ...
    @property
    def chain(self) -> str: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def point_names(self) -> list[str]: ...
    @property
    def n_params(self) -> int: ...
    @property
    def training(self) -> dict[str, Any]:
        """The training record: data, settings, epochs, score, command."""
        ...

class Looker:
    """Learning the body by looking, driven from outside: `next()` the postures to move to, then
    `add(q, seen)` what the encoders read and where the camera saw the points (None when it did
    not). The first looks are babbled, the rest chosen where the schema is least sure."""

    def __init__(
        self,
        body: Body,
        *,
        initial: int | None = None,
        batch: int = 5,
        candidates: int = 1000,
        active: bool = True,
        seed: int = 1,
        focus_points: list[str] | None = None,
        tolerance: dict[str, float] | None = None,
        link_radius: float | None = None,
        camera: dict[str, Any] | None = None,
    ) -> None:
        """`link_radius` (m): looks keep the description's links, capsules of that radius, clear
        of one another. `camera`: `position`, `look_at` (m), `fovy_deg`, `width`, `height`, and
        optionally `marker_radius` (m) and `margin_px`: looks keep every marker inside that view
        and, with `link_radius`, not hidden behind a link."""
    def next(self, count: int = 1) -> F64:
        """(count, dof) postures to look from (rad)."""
    def add(
        self, q: ArrayLike, seen: ArrayLike | None = None, covariance: ArrayLike | None = None
    ) -> None:
        """One look: readings (dof,) rad, seen points (points, 3) m or None, and optionally each
        seen point's covariance (points, 3, 3) m²: while every kept look gives one, the fits
        weigh each sighting by its own."""
    @property
    def looks(self) -> int: ...
    @property
    def plan_ms_per_look(self) -> float: ...
    def schema(self) -> Schema:
        """The schema fitted so far, its posterior recorded."""
    def dataset(self) -> Dataset: ...
    def predicted_error(self, q: ArrayLike) -> list[dict[str, Any]]:
        """Per point: sigma_mm, p95_mm, unidentified."""
    def observability(self) -> dict[str, Any]:
        """numbers, rank, condition, unidentified (sentences)."""

class Dataset:
    """Joint values and point positions recorded from a body."""

    @staticmethod
    def load(path: Path) -> Dataset: ...
    def save(self, path: Path) -> None: ...
    def __len__(self) -> int: ...
    @property
    def q(self) -> F64:
        """(N, dof)."""
    @property
    def points(self) -> F64:
        """(N, points, 3) m."""
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def point_names(self) -> list[str]: ...

class Body:
    """A robot's body as it knows itself (its description or a learnt schema), with the exact
    description beside it as the judge.

    ``Body("icub", chain="right_arm_torso", exact=True)``, ``Body(urdf="arm.urdf",
    base="base_link", tip="tool0")`` or ``Body("icub", schema="file.safetensors")``. Without
    ``exact`` or ``schema`` a built-in robot uses its shipped schema where one is learnt for
    the chain, and its description otherwise.
    """

    def __init__(
        self,
        robot: Optional[str] = None,
        chain: Optional[str] = None,
        *,
        urdf: Optional[Path] = None,
        base: Optional[str] = None,
        tip: Optional[str] = None,
        exact: Optional[bool] = None,
        schema: Union[Path, Schema, None] = None,
        points: Optional[Sequence[str]] = None,
        restarts: int = 10,
        seed: int = 1,
        pose_goals: Optional[float] = None,
    ) -> None: ...
    @property
    def dof(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def point_names(self) -> list[str]: ...
    @property
    def knowledge(self) -> Literal["exact", "schema"]: ...
    @property
    def limits(self) -> F64:
        """(dof, 2) each joint's (min, max)."""
    @property
    def start(self) -> F64:
        """(dof,) where reaches start by default."""
    @property
    def trusted_box(self) -> Optional[F64]:
        """(2, 3) min and max corners (m) of where the schema is trusted; None: everywhere."""
    def random_postures(self, count: int, seed: int = 1) -> F64: ...
    def fk(self, q: ArrayLike) -> F64:
        """(N, dof) → (N, points, 3) m; (dof,) → (points, 3). By the body model."""
    def true_fk(self, q: ArrayLike) -> F64:
        """As :meth:`fk`, by the description."""
    def predicted_error(self, q: ArrayLike) -> list[dict[str, Any]] | None:
        """Per point at (dof,): sigma_mm, p95_mm, unidentified; None without a posterior."""
    def observability(self) -> dict[str, Any] | None:
        """What the schema's looks identify; None without a posterior."""
    def jacobian(self, q: ArrayLike) -> F64:
        """(N, dof) → (N, 3·points, dof); (dof,) → (3·points, dof)."""
    def reach(self, targets: ArrayLike, start: Optional[ArrayLike] = None) -> ReachResult:
        """Targets (N, 3) or (3,) m, in parallel on all cores, the interpreter released."""
    def reach_pose_path(
        self,
        positions: ArrayLike,
        quaternions: Optional[ArrayLike] = None,
        *,
        axis: Optional[Literal["x", "y", "z", "-x", "-y", "-z"]] = None,
        toward: Optional[ArrayLike] = None,
        start: Optional[ArrayLike] = None,
        tolerance_m: Optional[float] = None,
        tolerance_rad: Optional[float] = None,
    ) -> Tuple[ReachResult, List[float], Optional[str]]:
        """Follows pose goals as a path on one branch: each goal from the last one's posture.
        Returns the result of the goals followed (the first M of N), each step's largest joint
        motion (rad, 0 for the first), and why the path broke (``None``: every goal followed)."""
        ...

    def reach_pose(
        self,
        positions: ArrayLike,
        quaternions: Optional[ArrayLike] = None,
        *,
        axis: Optional[Literal["x", "y", "z", "-x", "-y", "-z"]] = None,
        toward: Optional[ArrayLike] = None,
        tolerance_m: Optional[float] = None,
        tolerance_rad: Optional[float] = None,
    ) -> ReachResult:
        """Positions (N, 3) m with quaternions (N, 4) w, x, y, z, or one hand axis pointing
        toward (N, 3) or (3,). Needs ``Body(..., pose_goals=lever_m)``. Each ends polished until
        the hand is within ``tolerance_m`` and ``tolerance_rad`` (default 1e-5 m and 1e-5 rad)
        by the body model."""
    def imagine(
        self, target: ArrayLike, start: Optional[ArrayLike] = None, rate: float = 100.0
    ) -> Imagined:
        """One target (3,) m; the motion sampled at ``rate`` per second."""

def robots() -> list[str]: ...
def read_targets(path: Union[str, PathLike], points: Sequence[str]) -> npt.NDArray[np.float64]:
    """A targets CSV (``bodyschema reach --targets``' format, mm): (n, len(points), 3) in m."""
def babble(
    body: Body,
    samples: int = 2000,
    *,
    seed: int = 1,
    noise: float = 0.0,
    ranges: Optional[ArrayLike] = None,
    box: Optional[ArrayLike] = None,
) -> Dataset:
    """Random postures of the body's description within its limits (or ``ranges``, (dof, 2)),
    kept where every point lies in ``box`` ((2, 3) m), with Gaussian ``noise`` (m)."""

def train(
    data: Dataset,
    kind: Literal["chain", "mlp"] = "chain",
    *,
    body: Optional[Body] = None,
    hidden: Optional[Sequence[int]] = None,
    epochs: Optional[int] = None,
    seed: int = 1,
    time_limit_s: Optional[float] = None,
    progress: Optional[Callable[[dict[str, float]], Optional[bool]]] = None,
) -> Schema:
    """Learns a schema as ``bodyschema train`` does: for "mlp", the layers and epochs come from
    the command's recipe unless given. The schema's ``training`` record holds the data, the
    settings and the score against the description (``whole_range_rmse_mm``).
    ``progress(info)`` is called per start (chain) or epoch (mlp); returning False stops early,
    keeping the best so far. Ctrl-C stops it and raises KeyboardInterrupt."""
