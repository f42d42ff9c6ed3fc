"""Type stubs of the extension module. Arrays are float64 numpy arrays; samples are rows."""

from os import PathLike
from typing import Any, Callable, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Array = npt.NDArray[np.float64]
Path = Union[str, PathLike]
Regressor = Callable[[Array], Union[ArrayLike, Tuple[ArrayLike, ArrayLike]]]

__version__: str

class Chain:
    """A serial kinematic chain from a URDF, between a base and a tip link."""

    @staticmethod
    def from_urdf(path: Path, base: str, tip: str) -> "Chain": ...
    @staticmethod
    def shipped(name: str) -> "Chain":
        """`"iiwa7"` or `"lwr4"`, up to the wiping tool tip."""
    @property
    def dof(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def robot_name(self) -> str: ...
    @property
    def base_link(self) -> str: ...
    @property
    def tip_link(self) -> str: ...
    @property
    def urdf_sha256(self) -> str: ...
    def limits(self) -> Tuple[Array, Array, Array]:
        """`(lower, upper, velocity)`, each `(n,)`."""
    def fk(self, q: ArrayLike) -> Array:
        """Tool pose `(4, 4)` for `q` `(n,)`; `(T, 4, 4)` for `(T, n)`."""
    def jacobian(self, q: ArrayLike) -> Array:
        """`[v; ω]` of the tool point: `(6, n)` or `(T, 6, n)`."""
    def tool_features(self, q: ArrayLike) -> Tuple[Array, Array]:
        """`J_T` `(9, n)` and `Φ_b` `(10,)` (eqs 29-30), or batched `(T, 9, n)`, `(T, 10)`."""

class Demonstration:
    """One demonstration: times, positions and actions as `(T,)` and `(T, n)` arrays."""

    def __init__(
        self,
        name: str,
        joint_names: Sequence[str],
        t: ArrayLike,
        q: ArrayLike,
        u: Optional[ArrayLike] = None,
        wrench: Optional[ArrayLike] = None,
        wrench_frame: str = "ft_sensor",
        metadata: Optional[dict[str, str]] = None,
    ) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def t(self) -> Array: ...
    @property
    def stamps_ns(self) -> npt.NDArray[np.uint64]: ...
    @property
    def q(self) -> Array: ...
    @property
    def u(self) -> Array: ...
    @property
    def wrench(self) -> Optional[Array]: ...
    @property
    def wrench_frame(self) -> Optional[str]: ...
    @property
    def velocity_source(self) -> str: ...
    @property
    def metadata(self) -> dict[str, str]: ...
    @property
    def annotations(self) -> list[Tuple[str, float, float]]: ...
    def __len__(self) -> int: ...

class Dataset:
    """Demonstrations with the dataset's robot, URDF file and hash."""

    @property
    def robot(self) -> str: ...
    @property
    def urdf_file(self) -> Optional[str]: ...
    @property
    def urdf_sha256(self) -> Optional[str]: ...
    @property
    def demonstrations(self) -> list[Demonstration]: ...
    def __len__(self) -> int: ...
    def __getitem__(self, i: int) -> Demonstration: ...

def read_dataset(path: Path) -> Dataset: ...
def write_dataset(
    path: Path,
    demonstrations: Sequence[Demonstration],
    chain: Optional[Chain] = None,
    robot: Optional[str] = None,
) -> None: ...
def import_ros2(
    path: Path,
    chain: Optional[Chain] = None,
    joint_topic: str = "/joint_states",
    wrench_topic: Optional[str] = None,
    velocity: str = "message",
    window: int = 11,
    order: int = 3,
    time: str = "header",
    outliers: str = "drop",
    name: Optional[str] = None,
    skip_damaged_chunks: bool = False,
) -> Tuple[Demonstration, dict[str, Any]]: ...

class ConstraintModel:
    """A learnt constraint `A(x) u = b(x)`, `A = W_A Φ_A(x)`, `b = W_b Φ_b(x)`."""

    @property
    def s(self) -> int: ...
    @property
    def n(self) -> int: ...
    @property
    def w_a(self) -> Array: ...
    @property
    def w_b(self) -> Array: ...
    @property
    def eigenvalues(self) -> list[float]: ...
    @property
    def regressor(self) -> str: ...
    @property
    def diagnosis(self) -> dict[str, Any]: ...
    def A(self, x: Optional[ArrayLike] = None, *, phi_a: Optional[ArrayLike] = None, phi_b: Optional[ArrayLike] = None) -> Array: ...
    def b(self, x: Optional[ArrayLike] = None, *, phi_a: Optional[ArrayLike] = None, phi_b: Optional[ArrayLike] = None) -> Array: ...
    def N(self, x: Optional[ArrayLike] = None, *, phi_a: Optional[ArrayLike] = None, phi_b: Optional[ArrayLike] = None) -> Array: ...
    def split(self, x: Optional[ArrayLike], u: ArrayLike, *, phi_a: Optional[ArrayLike] = None, phi_b: Optional[ArrayLike] = None) -> Tuple[Array, Array]: ...
    def j1(self, x: Optional[ArrayLike], u: ArrayLike, *, phi_a: Optional[ArrayLike] = None, phi_b: Optional[ArrayLike] = None) -> float: ...

def learn_constraint(
    x: Union[ArrayLike, Sequence[ArrayLike], None],
    u: Union[ArrayLike, Sequence[ArrayLike]],
    regressor: Union[str, Regressor, None] = None,
    chain: Optional[Chain] = None,
    s: Optional[int] = None,
    with_task: bool = False,
    phi_a: Optional[ArrayLike] = None,
    phi_b: Optional[ArrayLike] = None,
) -> ConstraintModel: ...

class Policy:
    """A fitted null-space policy `π(x)`."""

    @property
    def kind(self) -> str: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def n(self) -> int: ...
    @property
    def parameters(self) -> list[float]: ...
    def evaluate(self, x: ArrayLike, constraint: Optional[ConstraintModel] = None) -> Array: ...
    def costs(self, x: ArrayLike, u: ArrayLike, constraint: ConstraintModel) -> dict[str, float]: ...

def fit_policy(
    x: Union[ArrayLike, Sequence[ArrayLike]],
    u: Union[ArrayLike, Sequence[ArrayLike]],
    constraint: Union[ConstraintModel, Sequence[ConstraintModel]],
    local_models: int = 0,
    bias: bool = True,
    ridge: float = 0.0,
    seed: int = 1,
) -> Policy: ...
def nupe(pi_true: ArrayLike, pi_hat: ArrayLike) -> float: ...
def nppe(x: ArrayLike, u: ArrayLike, constraint: ConstraintModel, pi_true: ArrayLike, pi_hat: ArrayLike) -> float: ...
def ncpe(x: ArrayLike, u: ArrayLike, constraint: ConstraintModel, pi_hat: ArrayLike) -> float: ...

class Model:
    """A model file's content, interoperable with the CLI."""

    def save(self, path: Path) -> None: ...
    @property
    def version(self) -> int: ...
    @property
    def robot(self) -> str: ...
    @property
    def training(self) -> list[dict[str, Any]]: ...
    @property
    def notes(self) -> list[str]: ...
    @property
    def warnings(self) -> list[str]: ...
    @property
    def diagnoses(self) -> list[Tuple[str, str]]: ...
    @property
    def start_pose(self) -> Optional[list[float]]: ...
    def policy(self, chain: Chain) -> Policy: ...
    def constraint(self, chain: Chain) -> ConstraintModel: ...
    def evaluate(
        self,
        chain: Chain,
        demonstrations: Union[Dataset, Demonstration, Sequence[Demonstration]],
        reference: Optional["Model"] = None,
        source: Optional[str] = None,
    ) -> list[dict[str, Any]]: ...

def learn(
    chain: Chain,
    demonstrations: Union[Dataset, Demonstration, Sequence[Demonstration]],
    task: str = "planar_surface",
    constraints: Optional[int] = None,
    with_task: bool = False,
    local_models: int = 0,
    constraint_local_models: int = 0,
    kappa: Optional[str] = None,
    eta: Optional[Sequence[int]] = None,
    tool_axis: Optional[Tuple[float, float, float]] = None,
    ridge: float = 1e-9,
    seed: int = 1,
) -> Model: ...
def learn_recordings(
    chain: Chain,
    paths: Sequence[Path],
    task: str = "planar_surface",
    constraints: Optional[int] = None,
    with_task: bool = False,
    local_models: int = 0,
    kappa: Optional[str] = None,
    eta: Optional[Sequence[int]] = None,
    tool_axis: Optional[Tuple[float, float, float]] = None,
    ridge: float = 1e-9,
    seed: int = 1,
    joint_topic: str = "/joint_states",
    time: str = "header",
    outliers: str = "drop",
    skip_damaged_chunks: bool = False,
) -> Tuple[Model, list[dict[str, Any]]]:
    """Learns from ROS 2 recordings (one demonstration each) without holding them, in passes
    that keep only sums: the model `learn` gives on the imported recordings, and per
    demonstration what was read (`path`, `name`, `samples`, `chunks`, `dropped`,
    `skipped_chunks`, `passes`). A capl dataset among `paths` is read the same way, one
    demonstration at a time."""
    ...

def recording_stats(
    chain: Chain,
    paths: Sequence[Path],
    output: Path,
    task: str = "constant",
    constraints: Optional[int] = None,
    with_task: bool = False,
    local_models: int = 0,
    kappa: Optional[str] = None,
    eta: Optional[Sequence[int]] = None,
    tool_axis: Optional[Tuple[float, float, float]] = None,
    seed: int = 1,
    after: Optional[Sequence[Path]] = None,
    joint_topic: str = "/joint_states",
    time: str = "header",
    outliers: str = "drop",
    skip_damaged_chunks: bool = False,
) -> dict[str, Any]:
    """One round's sums of ROS 2 recordings written to the statistics file `output`: the
    constraint statistics, or, `after` the earlier rounds' files (every recording's, in the
    order `learn_from_stats` gets them), the next round's (as `capl stats`). One call per
    recording is one job of a map over a fleet's files; a capl dataset among `paths` gives the
    sums of each of its demonstrations. Returns `round`, `path`, `recordings`
    (`(name, samples)`) and the first round's `reports`."""
    ...

def merge_stats(files: Sequence[Path], output: Path) -> list[Tuple[str, int]]:
    """Statistics files of one round merged into one written to `output` (as `capl stats
    --merge`), for later rounds' jobs to read few files; returns the first round's recordings'
    `(name, samples)` it holds (none for a later round)."""
    ...

def learn_from_stats(
    chain: Chain,
    files: Sequence[Path],
    task: str = "constant",
    constraints: Optional[int] = None,
    with_task: bool = False,
    local_models: int = 0,
    kappa: Optional[str] = None,
    eta: Optional[Sequence[int]] = None,
    tool_axis: Optional[Tuple[float, float, float]] = None,
    ridge: float = 1e-9,
    seed: int = 1,
) -> Model:
    """Merges statistics files (every round the task takes) and learns the model
    `learn_recordings` learns from the recordings they summarise, to the byte; raises
    `RoundNeeded` (naming the next round) when the files lack one."""
    ...

def load_model(path: Path) -> Model: ...

class Controller:
    """The force-based controller of §5 running a model's policy, or with `model=None` a
    callable `policy(q) -> (n,)`; keyword arguments set its parameters (`f_c`, …)."""

    def __init__(
        self,
        model: Optional[Model],
        chain: Chain,
        task: str = "force",
        normal: Optional[Tuple[float, float, float]] = None,
        point: Optional[Tuple[float, float, float]] = None,
        k_p: float = 10.0,
        policy: Optional[Callable[[Array], ArrayLike]] = None,
        **config: float,
    ) -> None: ...
    def step(self, q: ArrayLike, wrench: ArrayLike, dt: float) -> dict[str, Any]: ...
    @property
    def mode(self) -> str: ...
    def reset(self) -> None: ...

class Surface:
    """A simulated surface."""

    @staticmethod
    def plane(point: Sequence[float], normal: Sequence[float]) -> "Surface": ...
    @staticmethod
    def sphere(centre: Sequence[float], radius: float, inside: bool = False) -> "Surface": ...
    @staticmethod
    def panel_below(chain: Chain, q0: ArrayLike) -> "Surface": ...

class World:
    """capl-sim's world: kinematic arm, surface, sponge contact, force/torque sensor."""

    def __init__(
        self,
        chain: Chain,
        surface: Surface,
        q0: ArrayLike,
        seed: int = 1,
        servo: Optional[str] = None,
        robot: Optional[dict[str, float]] = None,
    ) -> None: ...
    def step(self, u: ArrayLike, dt: float) -> None: ...
    @property
    def q(self) -> Array: ...
    @property
    def t(self) -> float: ...
    @property
    def reading(self) -> Array: ...
    @property
    def in_contact(self) -> bool: ...
    @property
    def tool_position(self) -> Tuple[float, float, float]: ...

def simulate(
    model: Model,
    chain: Chain,
    surface: Surface,
    q0: Optional[ArrayLike] = None,
    seconds: float = 10.0,
    seed: int = 1,
    servo: Optional[str] = None,
    robot: Optional[dict[str, float]] = None,
    output: Optional[Path] = None,
    **settings: float,
) -> dict[str, Any]: ...
def serve_live(
    path: Path,
    addr: str = "127.0.0.1:8765",
    wait: Optional[float] = None,
    speed: float = 1.0,
    on_ready: Optional[Callable[[str], None]] = None,
) -> dict[str, Any]:
    """Serves an MCAP file to Foxglove over its WebSocket protocol, each message at its time."""
