"""The transfer experiments of thesis §2.4-2.5 (figs. 2.3-2.7), shared by ``stack maze dp`` and
``scripts/exp_maze_transfer.py``.

Pieces (each usable alone):

- :class:`PoolSpec` / :func:`ensure_pool`: the pool of 30 training and 10 test mazes from the
  random generator (§2.4), with generator settings chosen so that value iteration needs several
  trials (see ``docs/dp_transfer.md``); a pool written once is reloaded from its files.
- :func:`solve_training_set`: the training mazes solved by value iteration (1000 sweeps, the
  on-disk cache of :func:`stack.maze.dp_protocol.solve_value_iteration`).
- :func:`build_classifier` / :func:`transferred_policy`: the intermediate policy (§2.3.2) filled
  from the solved training mazes and the initial policy of a test maze, optionally cached on disk.
- :func:`measure`: the §2.4 protocol of one method on one maze.
- :class:`ExperimentConfig`, :class:`RunSpec`, :func:`plan_tasks`, :func:`run_task`,
  :func:`load_results`, :func:`relative_computation`: the experiment as independent runs, one
  result file per (maze, method, training count, sequence, variant), so that an interrupted
  experiment resumes from what is done.

No matplotlib here (figures: :mod:`stack.maze.transfer_figures`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from stack._files import write_bytes_atomic
from stack.errors import InvalidInputError
from stack.maze.dp import DPGridConfig, MazeDP, MazeDPConfig, build_maze_dp
from stack.maze.dp_protocol import ProtocolConfig, ProtocolResult, ViSolution, run_protocol, solve_value_iteration
from stack.maze.features import DESCRIPTIONS, FeatureConfig
from stack.maze.generator import POOL_FORMAT, GeneratorConfig, generate_pool
from stack.maze.layout import Maze, load_maze
from stack.maze.transfer import IntermediatePolicy, TransferConfig, initial_policy

__all__ = [
    "TRAIN_COUNTS",
    "FULL_UPDATE_FRACTIONS",
    "DEFAULT_CACHE_DIR",
    "COARSE_GRID",
    "TRAINING_SWEEPS",
    "PoolSpec",
    "Pool",
    "ensure_pool",
    "solve_training_set",
    "build_classifier",
    "transferred_policy",
    "cached_transferred_policy",
    "measure",
    "RunSpec",
    "ExperimentConfig",
    "quick_config",
    "Task",
    "plan_tasks",
    "run_task",
    "solve_training_task",
    "training_jobs",
    "policy_agreement",
    "result_path",
    "load_results",
    "charged_backups",
    "relative_computation",
]

#: Training counts of figs. 2.4-2.7 (the thesis' x axis; fig. 2.3 shows 1, 2, 3, 5, 10).
TRAIN_COUNTS = (1, 2, 3, 5, 10)
#: Full-update fractions of fig. 2.7 (0.1 %, 0.5 % = the default, 2 %, 5 %).
FULL_UPDATE_FRACTIONS = (0.001, 0.005, 0.02, 0.05)
#: Default cache of solved mazes and initial policies (git-ignored).
DEFAULT_CACHE_DIR = Path("results/dp_cache")
#: A coarse grid for tests and ``--quick``: 6 mm, 25 mm/s (49 x 32 x 5 x 5 = 39,200 nodes on a
#: 289 x 184 mm board instead of 487,134).
COARSE_GRID = DPGridConfig(position_resolution_m=0.006, velocity_resolution_m_s=0.025)
#: Value-iteration sweeps that solve a training maze (the protocol's budget, §2.4).
TRAINING_SWEEPS = 1000
#: Format tag of the result and initial-policy files.
RESULT_FORMAT = "stack-dp-transfer-run/1"
POLICY_FORMAT = "stack-dp-initial-policy/1"


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def _digest(text: str, n: int = 16) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:n]


_write_atomic = write_bytes_atomic  # stack._files


# =============================================================================== pools
@dataclass(frozen=True, kw_only=True)
class PoolSpec:
    """A pool of the random generator (thesis §2.4: 30 training, 10 test mazes).

    The defaults are the experiment's pool: hard difficulty with goal paths of 0.40-0.55 m (the
    generator's defaults, medium and 0.15-0.40 m, give mazes value iteration solves at its very
    first trial, which leaves relative computation on the protocol's floor; see
    ``docs/dp_transfer.md`` for the measured sweeps). ``max_attempts`` is raised because long
    goal paths are rare draws.

    Attributes:
        seed: the pool's seed (:func:`stack.maze.generator.generate_pool`).
        train, test: numbers of training and test mazes.
        difficulty: generator difficulty.
        min_path_m, max_path_m: goal-path bounds [m].
        max_attempts: generator attempts per maze.
    """

    seed: int = 0
    train: int = 30
    test: int = 10
    difficulty: str = "hard"
    min_path_m: float = 0.40
    max_path_m: float = 0.55
    max_attempts: int = 3000

    def __post_init__(self) -> None:
        for name in ("seed", "train", "test", "max_attempts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "max_attempts" else 0):
                raise InvalidInputError(name, "must be a non-negative integer", v)
        self.generator_config()  # validates the rest

    def generator_config(self) -> GeneratorConfig:
        """The generator settings (seed and difficulty are set per maze by ``generate_pool``)."""
        return GeneratorConfig(difficulty=self.difficulty, min_path_m=self.min_path_m, max_path_m=self.max_path_m,
                               max_attempts=self.max_attempts)


@dataclass(frozen=True, eq=False)
class Pool:
    """A loaded pool: the mazes and the manifest (``pool.json``)."""

    train: tuple[Maze, ...]
    test: tuple[Maze, ...]
    manifest: dict
    directory: Path


def _manifest_matches(manifest: dict, spec: PoolSpec) -> bool:
    gen = dataclasses.asdict(spec.generator_config())
    settings = {k: v for k, v in gen.items() if k not in ("seed", "difficulty")}
    return (manifest.get("format") == POOL_FORMAT and manifest.get("seed") == spec.seed
            and manifest.get("difficulty") == spec.difficulty and manifest.get("train") == spec.train
            and manifest.get("test") == spec.test and manifest.get("generator") == settings)


def ensure_pool(spec: PoolSpec, directory: str | Path) -> Pool:
    """Load the pool ``spec`` from ``directory`` when its manifest matches (every maze checked
    against the manifest's content hash), else generate it there (``generate_pool``; a
    directory holding anything else is refused by it)."""
    d = Path(directory)
    manifest_file = d / "pool.json"
    manifest = None
    if manifest_file.is_file():
        try:
            manifest = json.loads(manifest_file.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            manifest = None
    if manifest is None or not _manifest_matches(manifest, spec):
        generate_pool(seed=spec.seed, out_dir=d, train=spec.train, test=spec.test, difficulty=spec.difficulty,
                      config=spec.generator_config())
        manifest = json.loads(manifest_file.read_text(encoding="utf-8"))
    mazes: dict[str, list[Maze]] = {"train": [], "test": []}
    for entry in manifest["mazes"]:
        maze = load_maze(d / entry["file"])
        if maze.content_hash() != entry["content_hash"]:
            raise InvalidInputError("pool", "a maze file differs from the pool's manifest; regenerate the pool",
                                    str(d / entry["file"]))
        mazes[entry["pool"]].append(maze)
    return Pool(train=tuple(mazes["train"]), test=tuple(mazes["test"]), manifest=manifest, directory=d)


# ====================================================================== transfer pieces
def solve_training_set(mazes: Sequence[Maze], dp_config: MazeDPConfig, *, cache_dir: str | Path | None,
                       sweeps: int = TRAINING_SWEEPS,
                       on_solved: Callable[[int, ViSolution], None] | None = None) -> list[ViSolution]:
    """Solve every training maze by ``sweeps`` value-iteration sweeps (cached under ``cache_dir``;
    :func:`~stack.maze.dp_protocol.solve_value_iteration`). ``on_solved(i, solution)`` is called
    after each maze (progress)."""
    out = []
    for i, maze in enumerate(mazes):
        sol = solve_value_iteration(maze, dp_config=dp_config, sweeps=sweeps, cache_dir=cache_dir)
        out.append(sol)
        if on_solved is not None:
            on_solved(i, sol)
    return out


def build_classifier(mazes: Sequence[Maze], solutions: Sequence[ViSolution], dp_config: MazeDPConfig, *,
                     features: str = "velocity", feature_config: FeatureConfig | None = None,
                     transfer_config: TransferConfig | None = None,
                     classifier: IntermediatePolicy | None = None) -> IntermediatePolicy:
    """The intermediate policy (§2.3.2) filled from solved mazes: every legal non-terminal node
    whose value came from the goal (``values > 0`` and goal weight >= 0.5) with its greedy
    action. ``classifier``: add to this one instead of a new one."""
    if len(mazes) != len(solutions):
        raise InvalidInputError("solutions", "must have one entry per maze", len(solutions))
    clf = classifier if classifier is not None else IntermediatePolicy(features, features=feature_config,
                                                                        config=transfer_config)
    actions = dp_config.actions()
    for maze, sol in zip(mazes, solutions):
        clf.add_solution(maze, sol.grid, actions, sol.policy, values=sol.values, informed=sol.goal_weight >= 0.5)
    return clf


def _policy_key(test_maze: Maze, train_mazes: Sequence[Maze], dp_config: MazeDPConfig, features: str,
                feature_config: FeatureConfig, transfer_config: TransferConfig, sweeps: int) -> str:
    dp = dataclasses.asdict(dp_config)
    dp["physics"] = dataclasses.asdict(dp_config.physics_config())
    return _canonical({"format": POLICY_FORMAT, "test": test_maze.content_hash(),
                       "train": [m.content_hash() for m in train_mazes], "dp": dp, "features": features,
                       "feature_config": dataclasses.asdict(feature_config),
                       "transfer_config": dataclasses.asdict(transfer_config), "training_sweeps": int(sweeps)})


def _policy_file(cache_dir: str | Path, test_maze: Maze, key: str) -> Path:
    return Path(cache_dir) / f"init_{test_maze.content_hash()[:12]}_{_digest(key)}.npz"


def cached_transferred_policy(test_maze: Maze, test_dp: MazeDP, train_mazes: Sequence[Maze], *,
                              features: str = "velocity", cache_dir: str | Path,
                              feature_config: FeatureConfig | None = None,
                              transfer_config: TransferConfig | None = None,
                              sweeps: int = TRAINING_SWEEPS) -> tuple[np.ndarray, dict] | None:
    """The initial policy :func:`transferred_policy` stored under ``cache_dir`` for exactly these
    inputs, or None (missing, unreadable or for other inputs)."""
    fcfg = feature_config if feature_config is not None else FeatureConfig()
    tcfg = transfer_config if transfer_config is not None else TransferConfig()
    key = _policy_key(test_maze, train_mazes, test_dp.config, features, fcfg, tcfg, sweeps)
    path = _policy_file(cache_dir, test_maze, key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"][()]) != key or z["policy"].shape != (test_dp.n_states,):
                return None
            pi = z["policy"].astype(np.int64)
            meta = json.loads(str(z["meta"][()]))
    except (OSError, ValueError, KeyError, EOFError, json.JSONDecodeError):
        return None
    if pi.size and (pi.min() < 0 or pi.max() >= test_dp.n_actions):
        return None
    return pi, {**meta, "from_cache": True}


def transferred_policy(test_maze: Maze, test_dp: MazeDP, train_mazes: Sequence[Maze], *,
                       features: str = "velocity", cache_dir: str | Path | None = None,
                       solutions: Sequence[ViSolution] | None = None,
                       classifier: IntermediatePolicy | None = None,
                       feature_config: FeatureConfig | None = None, transfer_config: TransferConfig | None = None,
                       sweeps: int = TRAINING_SWEEPS) -> tuple[np.ndarray, dict]:
    """The initial policy of ``test_maze`` transferred from ``train_mazes`` (§2.3.2): their
    value-iteration solutions (``solutions``, or solved / loaded from ``cache_dir``) fill an
    intermediate policy (or ``classifier``, already filled with exactly these mazes) that is
    queried at every grid node of the test maze.

    With ``cache_dir`` the policy is stored as ``init_<maze>_<key hash>.npz`` there and reloaded
    when the test maze, the training mazes (in order), the DP config, the description and its
    settings are the same. Returns ``(policy (N,) int64, info)``; info: ``from_cache``,
    ``samples`` (classifier size), ``query_time_s``."""
    if features not in DESCRIPTIONS:
        raise InvalidInputError("features", f"must be one of {', '.join(sorted(DESCRIPTIONS))}", features)
    if not train_mazes:
        raise InvalidInputError("train", "transfer needs at least one training maze")
    fcfg = feature_config if feature_config is not None else FeatureConfig()
    tcfg = transfer_config if transfer_config is not None else TransferConfig()
    dp_config = test_dp.config
    if cache_dir is not None:
        hit = cached_transferred_policy(test_maze, test_dp, train_mazes, features=features, cache_dir=cache_dir,
                                        feature_config=fcfg, transfer_config=tcfg, sweeps=sweeps)
        if hit is not None:
            return hit
    if classifier is None:
        sols = solutions if solutions is not None else solve_training_set(train_mazes, dp_config,
                                                                          cache_dir=cache_dir, sweeps=sweeps)
        classifier = build_classifier(train_mazes, sols, dp_config, features=features, feature_config=fcfg,
                                      transfer_config=tcfg)
    elif classifier.n_mazes != len(train_mazes) or classifier.description_name != features:
        raise InvalidInputError("classifier", f"must hold the {len(train_mazes)} training mazes' {features} features")
    t0 = time.perf_counter()
    pi = initial_policy(test_maze, test_dp, classifier)
    meta = {"samples": len(classifier), "query_time_s": round(time.perf_counter() - t0, 3)}
    if cache_dir is not None:
        key = _policy_key(test_maze, train_mazes, dp_config, features, fcfg, tcfg, sweeps)
        buf = io.BytesIO()
        np.savez(buf, key=np.array(key), policy=pi.astype(np.int8), meta=np.array(json.dumps(meta)))
        _write_atomic(_policy_file(cache_dir, test_maze, key), buf.getvalue())
    return pi, {**meta, "from_cache": False}


def measure(test_dp: MazeDP, method: str, *, protocol: ProtocolConfig | None = None,
            initial_policy: np.ndarray | None = None) -> ProtocolResult:
    """The §2.4 protocol (:func:`~stack.maze.dp_protocol.run_protocol`): ``"vi"`` from zeros, or
    ``"transfer"`` = generalized policy iteration from the transferred ``initial_policy``."""
    if method == "vi":
        return run_protocol(test_dp, "vi", config=protocol)
    if method == "transfer":
        if initial_policy is None:
            raise InvalidInputError("initial_policy", "transfer needs an initial policy")
        return run_protocol(test_dp, "gpi", initial_policy=initial_policy, config=protocol)
    raise InvalidInputError("method", "must be 'vi' or 'transfer'", method)


# ========================================================================== experiment
@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """One measurement: a method on one test maze (index into the pool's test mazes).

    Attributes:
        test: test-maze index.
        method: ``"vi"`` or ``"transfer"``.
        n_actions: 9 or 25.
        features: local description (transfer).
        sequence: training sequence index (transfer; :attr:`ExperimentConfig.sequences`).
        n_train: training mazes used: the first ``n_train`` of the sequence (transfer).
        full_backup_fraction: GPI's full-update fraction (transfer).
        gpi_trial: ``"values"`` (greedy on the values, thesis §2.4) or ``"policy"`` (transfer).
    """

    test: int
    method: str
    n_actions: int = 9
    features: str = "velocity"
    sequence: int = 0
    n_train: int = 0
    full_backup_fraction: float = 0.005
    gpi_trial: str = "values"

    def run_id(self) -> str:
        if self.method == "vi":
            return f"test{self.test:02d}_vi_a{self.n_actions}"
        return (f"test{self.test:02d}_transfer_{self.features}_a{self.n_actions}_f{self.full_backup_fraction:g}_"
                f"{self.gpi_trial}_seq{self.sequence}_n{self.n_train:02d}")

    def policy_group(self) -> tuple:
        """Runs with the same group share the initial policy."""
        return (self.test, self.n_actions, self.features, self.sequence, self.n_train)


def _default_sequences() -> tuple[tuple[int, ...], ...]:
    return (tuple(range(0, 10)), tuple(range(10, 20)))


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """The experiment of figs. 2.3-2.7.

    Attributes:
        pool: the pool of mazes.
        grid: the DP grid (the thesis' by default).
        protocol: the §2.4 schedule (its ``gpi_trial``, ``full_backup_fraction`` are set per run;
            ``seed`` is GPI's).
        train_counts: training counts (x axis of figs. 2.4-2.7).
        sequences: two (or more) training sequences, indices into the training pool (fig. 2.4:
            solid and dashed).
        tests: test-maze indices (fig. 2.4 averages over them).
        figure_test: the one test maze of figs. 2.3, 2.5, 2.6, 2.7 (thesis: "one test maze").
        fractions: full-update fractions of fig. 2.7.
        policy_trial_sequences: sequences also measured with GPI trials that follow GPI's policy
            (``gpi_trial="policy"``, reported beside the thesis' greedy-on-values trials).
        figure_sequence: the training sequence of figs. 2.3, 2.5-2.7.
        training_sweeps: value-iteration sweeps that solve a training maze (1000: the budget).
        all_curves: run every measurement over the whole budget (the curve of fig. 2.3); default
            False: only the figure test maze's runs do, the others stop at their first successful
            trial (all that relative computation needs).
    """

    pool: PoolSpec = field(default_factory=PoolSpec)
    grid: DPGridConfig = field(default_factory=DPGridConfig)
    protocol: ProtocolConfig = field(default_factory=lambda: ProtocolConfig(gpi_trial="values"))
    train_counts: tuple[int, ...] = TRAIN_COUNTS
    sequences: tuple[tuple[int, ...], ...] = field(default_factory=_default_sequences)
    tests: tuple[int, ...] = tuple(range(10))
    figure_test: int = 0
    fractions: tuple[float, ...] = FULL_UPDATE_FRACTIONS
    policy_trial_sequences: tuple[int, ...] = (0,)
    figure_sequence: int = 0
    training_sweeps: int = TRAINING_SWEEPS
    all_curves: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.training_sweeps, bool) or not isinstance(self.training_sweeps, int) or self.training_sweeps < 1:
            raise InvalidInputError("training_sweeps", "must be a positive integer", self.training_sweeps)
        object.__setattr__(self, "train_counts", tuple(int(n) for n in self.train_counts))
        object.__setattr__(self, "sequences", tuple(tuple(int(i) for i in s) for s in self.sequences))
        object.__setattr__(self, "tests", tuple(int(t) for t in self.tests))
        object.__setattr__(self, "fractions", tuple(float(f) for f in self.fractions))
        object.__setattr__(self, "policy_trial_sequences", tuple(int(s) for s in self.policy_trial_sequences))
        if not self.train_counts or min(self.train_counts) < 1:
            raise InvalidInputError("train_counts", "must be positive integers", self.train_counts)
        if not self.sequences:
            raise InvalidInputError("sequences", "at least one training sequence")
        for s in self.sequences:
            if len(s) < max(self.train_counts):
                raise InvalidInputError("sequences", f"each needs >= {max(self.train_counts)} training mazes", s)
            if min(s) < 0 or max(s) >= self.pool.train:
                raise InvalidInputError("sequences", f"indices must be in [0, {self.pool.train})", s)
        if not self.tests or min(self.tests) < 0 or max(self.tests) >= self.pool.test:
            raise InvalidInputError("tests", f"indices must be in [0, {self.pool.test})", self.tests)
        if self.figure_test not in self.tests:
            raise InvalidInputError("figure_test", "must be one of the tests", self.figure_test)
        if not 0 <= self.figure_sequence < len(self.sequences):
            raise InvalidInputError("figure_sequence", "must index a sequence", self.figure_sequence)
        for f in self.fractions:
            if not 0.0 < f <= 1.0:
                raise InvalidInputError("fractions", "must be in (0, 1]", f)
        for s in self.policy_trial_sequences:
            if not 0 <= s < len(self.sequences):
                raise InvalidInputError("policy_trial_sequences", "must index sequences", s)

    def dp_config(self, n_actions: int = 9) -> MazeDPConfig:
        return MazeDPConfig(grid=self.grid, n_actions=n_actions)

    def protocol_for(self, spec: RunSpec) -> ProtocolConfig:
        """The protocol of one run: its GPI settings; stopping at the first success unless the
        run's curve is wanted (the figure test maze, or :attr:`all_curves`)."""
        stop = not (self.all_curves or spec.test == self.figure_test)
        if spec.method == "vi":
            return dataclasses.replace(self.protocol, stop_when_solved=stop)
        return dataclasses.replace(self.protocol, full_backup_fraction=spec.full_backup_fraction,
                                   gpi_trial=spec.gpi_trial, stop_when_solved=stop)

    def runs(self) -> list[RunSpec]:
        """Every measurement of the experiment (duplicates removed, in a stable order)."""
        runs: list[RunSpec] = []
        default_f = self.protocol.full_backup_fraction
        for t in self.tests:
            runs.append(RunSpec(test=t, method="vi"))
            for s in range(len(self.sequences)):
                for n in self.train_counts:
                    runs.append(RunSpec(test=t, method="transfer", sequence=s, n_train=n,
                                        full_backup_fraction=default_f))
                    if s in self.policy_trial_sequences:
                        runs.append(RunSpec(test=t, method="transfer", sequence=s, n_train=n,
                                            full_backup_fraction=default_f, gpi_trial="policy"))
        t, s = self.figure_test, self.figure_sequence
        runs.append(RunSpec(test=t, method="vi", n_actions=25))
        for n in self.train_counts:
            runs.append(RunSpec(test=t, method="transfer", features="quadrant", sequence=s, n_train=n,
                                full_backup_fraction=default_f))
            runs.append(RunSpec(test=t, method="transfer", n_actions=25, sequence=s, n_train=n,
                                full_backup_fraction=default_f))
            for f in self.fractions:
                runs.append(RunSpec(test=t, method="transfer", sequence=s, n_train=n, full_backup_fraction=f))
        seen, out = set(), []
        for r in runs:
            if r.run_id() not in seen:
                seen.add(r.run_id())
                out.append(r)
        return out

    def key(self) -> dict:
        """What every result depends on (stored in each result file and compared on resume)."""
        key = {"pool": dataclasses.asdict(self.pool), "grid": dataclasses.asdict(self.grid),
               "protocol": {k: v for k, v in dataclasses.asdict(self.protocol).items()
                            if k not in ("gpi_trial", "full_backup_fraction", "stop_when_solved")},
               "sequences": [list(s) for s in self.sequences], "training_sweeps": self.training_sweeps,
               "all_curves": self.all_curves, "figure_test": self.figure_test}
        return json.loads(_canonical(key))  # as stored in (and read back from) a result file


def quick_config(pool: PoolSpec | None = None) -> ExperimentConfig:
    """``--quick``: the coarse grid (:data:`COARSE_GRID`), a 600-sweep budget (trials at 200, 250,
    ..., 600; training mazes solved by 600 sweeps), 2 test mazes, training counts 1 and 2 from two
    sequences of 2, fractions 0.5 % and 2 %; a pool of 4 + 2 mazes. A preview of the pipeline,
    not of the thesis' numbers: on the coarse grid value iteration resolves these mazes badly."""
    p = pool if pool is not None else dataclasses.replace(PoolSpec(), train=4, test=2)
    return ExperimentConfig(pool=p, grid=COARSE_GRID, protocol=ProtocolConfig(gpi_trial="values", max_sweeps=600),
                            train_counts=(1, 2), sequences=((0, 1), (2, 3)), tests=tuple(range(min(2, p.test))),
                            figure_test=0, fractions=(0.005, 0.02), training_sweeps=600)


# ------------------------------------------------------------------------------ tasks
@dataclass(frozen=True)
class Task:
    """Runs done together in one process: one test maze, one action count, one description and
    one training sequence (the classifier grows along the sequence and each initial policy is
    shared by the runs of its training count), or value iteration."""

    test: int
    n_actions: int
    features: str
    sequence: int | None  # None: the value-iteration run(s)
    runs: tuple[RunSpec, ...]

    @property
    def cost(self) -> float:
        """Rough relative cost, for ordering (longest first)."""
        per = 25 / 9 if self.n_actions == 25 else 1.0
        if self.sequence is None:
            return 40.0 * per
        q = 6.0 if self.features == "quadrant" else 1.0
        return sum(15.0 * q + 10.0 for _ in self.runs) * per


def result_path(work_dir: str | Path, spec: RunSpec) -> Path:
    return Path(work_dir) / "runs" / f"{spec.run_id()}.json"


def _load_result(path: Path, key: dict) -> dict | None:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    if doc.get("format") != RESULT_FORMAT or doc.get("key") != key:
        return None
    return doc


def plan_tasks(config: ExperimentConfig, work_dir: str | Path) -> tuple[list[Task], int]:
    """The runs not yet done (no valid result file under ``work_dir/runs``), grouped into
    :class:`Task` s, longest first; and the number of runs already done."""
    key = config.key()
    todo: dict[tuple, list[RunSpec]] = {}
    done = 0
    for spec in config.runs():
        if _load_result(result_path(work_dir, spec), key) is not None:
            done += 1
            continue
        group = (spec.test, spec.n_actions, spec.features, None if spec.method == "vi" else spec.sequence)
        todo.setdefault(group, []).append(spec)
    tasks = [Task(test=g[0], n_actions=g[1], features=g[2], sequence=g[3], runs=tuple(r)) for g, r in todo.items()]
    tasks.sort(key=lambda t: -t.cost)
    return tasks, done


def policy_agreement(config: ExperimentConfig, pool: Pool, cache_dir: str | Path, *, test: int,
                     features: str = "velocity", n_actions: int = 9, sequence: int = 0) -> dict:
    """How good the transferred initial policies are on one test maze, per training count: the
    fraction of the test maze's training nodes (legal, non-terminal, value from the goal after
    ``config.training_sweeps`` sweeps of value iteration on the test maze itself, cached) where the
    initial policy takes the test maze's own greedy action; and the same for random policies (the
    chance level, 1 / A). Uses the initial policies cached by :func:`run_task` (None where
    missing)."""
    from stack.maze.transfer import training_nodes

    maze = pool.test[test]
    dp_config = config.dp_config(n_actions)
    dp = build_maze_dp(maze, dp_config)
    own = solve_value_iteration(maze, dp_config=dp_config, sweeps=config.training_sweeps, cache_dir=cache_dir, dp=dp)
    nodes = training_nodes(maze, dp, own.values, informed=own.goal_weight >= 0.5)
    out = {"test": test, "features": features, "n_actions": n_actions, "sequence": sequence,
           "nodes": int(nodes.size), "n_train": list(config.train_counts), "agreement": [],
           "chance": round(1.0 / n_actions, 4), "own_trial_reward": own.trial_reward}
    for n in config.train_counts:
        train = [pool.train[i] for i in config.sequences[sequence][:n]]
        hit = cached_transferred_policy(maze, dp, train, features=features, cache_dir=Path(cache_dir) / "policies",
                                        sweeps=config.training_sweeps)
        out["agreement"].append(None if hit is None else round(float(np.mean(hit[0][nodes] == own.policy[nodes])), 4))
    return out


def training_jobs(config: ExperimentConfig) -> list[tuple[int, int]]:
    """(training index, action count) pairs whose value-iteration solutions the runs need."""
    need: set[tuple[int, int]] = set()
    for spec in config.runs():
        if spec.method == "transfer":
            for i in config.sequences[spec.sequence][: spec.n_train]:
                need.add((i, spec.n_actions))
    return sorted(need, key=lambda p: (p[1], p[0]))


def solve_training_task(config: ExperimentConfig, pool_dir: str | Path, cache_dir: str | Path,
                        index: int, n_actions: int) -> dict:
    """Solve (or load) one training maze by value iteration; a few numbers for the summary."""
    pool = ensure_pool(config.pool, pool_dir)
    maze = pool.train[index]
    sol = solve_value_iteration(maze, dp_config=config.dp_config(n_actions), sweeps=config.training_sweeps,
                                cache_dir=cache_dir)
    return {"index": index, "n_actions": n_actions, "maze": maze.name, "solved": sol.solved,
            "trial_reward": sol.trial_reward, "solve_time_s": round(sol.solve_time_s, 2),
            "from_cache": sol.from_cache, "informed_nodes": int(np.count_nonzero(sol.goal_weight >= 0.5))}


def _result_doc(config: ExperimentConfig, spec: RunSpec, maze: Maze, dp: MazeDP, result: ProtocolResult,
                extra: dict) -> dict:
    summary = result.summary()
    return {"format": RESULT_FORMAT, "key": config.key(), "run": dataclasses.asdict(spec), "run_id": spec.run_id(),
            "maze": maze.name, "maze_hash": maze.content_hash(), "n_states": dp.n_states, "n_actions": dp.n_actions,
            "result": summary, **extra}


def run_task(config: ExperimentConfig, task: Task, *, work_dir: str | Path, pool_dir: str | Path,
             cache_dir: str | Path, on_run: Callable[[RunSpec, dict], None] | None = None) -> list[dict]:
    """Do the runs of ``task``; each result is written to ``result_path(work_dir, spec)``
    (atomically) as it completes, so an interrupted task loses at most its current run.
    ``on_run(spec, doc)`` is called after each run."""
    pool = ensure_pool(config.pool, pool_dir)
    maze = pool.test[task.test]
    dp = build_maze_dp(maze, config.dp_config(task.n_actions))
    docs = []

    def finish(spec: RunSpec, result: ProtocolResult, extra: dict) -> None:
        doc = _result_doc(config, spec, maze, dp, result, extra)
        _write_atomic(result_path(work_dir, spec), (json.dumps(doc, indent=1) + "\n").encode("utf-8"))
        docs.append(doc)
        if on_run is not None:
            on_run(spec, doc)

    if task.sequence is None:
        for spec in task.runs:
            finish(spec, measure(dp, "vi", protocol=config.protocol_for(spec)), {"build_time_s": dp.build_time_s})
        return docs
    sequence = config.sequences[task.sequence]
    by_n: dict[int, list[RunSpec]] = {}
    for spec in task.runs:
        by_n.setdefault(spec.n_train, []).append(spec)
    dp_config = config.dp_config(task.n_actions)
    classifier = IntermediatePolicy(task.features)
    added = 0
    policy_dir = Path(cache_dir) / "policies"
    for n in sorted(by_n):
        train = [pool.train[i] for i in sequence[:n]]
        sweeps = config.training_sweeps
        hit = cached_transferred_policy(maze, dp, train, features=task.features, cache_dir=policy_dir, sweeps=sweeps)
        if hit is None:
            sols = solve_training_set(train[added:], dp_config, cache_dir=cache_dir, sweeps=sweeps)
            build_classifier(train[added:], sols, dp_config, features=task.features, classifier=classifier)
            added = n
            hit = transferred_policy(maze, dp, train, features=task.features, cache_dir=policy_dir,
                                     classifier=classifier, sweeps=sweeps)
        pi, info = hit
        # The initial policy alone, as a node policy (thesis §2.3.2: it "gets stuck").
        alone = dp.trial(policy=pi, max_steps=config.protocol.trial_max_steps)
        for spec in by_n[n]:
            result = measure(dp, "transfer", protocol=config.protocol_for(spec), initial_policy=pi)
            finish(spec, result, {"initial_policy": {**info, "trial_outcome": alone.outcome,
                                                     "trial_reward": alone.reward, "trial_steps": alone.steps},
                                  "train_mazes": [m.name for m in train], "build_time_s": dp.build_time_s})
    return docs


def load_results(config: ExperimentConfig, work_dir: str | Path) -> dict[str, dict]:
    """Result documents by run id (valid ones only)."""
    key = config.key()
    out = {}
    for spec in config.runs():
        doc = _load_result(result_path(work_dir, spec), key)
        if doc is not None:
            out[spec.run_id()] = doc
    return out


def charged_backups(doc: dict) -> tuple[int, bool]:
    """Backups charged to a run: ``backups_to_solve`` if solved, else the backups of the whole
    1000-sweep budget (a lower bound of what solving would cost); and whether it was solved."""
    r = doc["result"]
    if r["solved"]:
        return int(r["backups_to_solve"]), True
    return int(r["total_backups"]), False


def relative_computation(config: ExperimentConfig, results: dict[str, dict], *, n_actions: int = 9,
                         features: str = "velocity", fraction: float | None = None, gpi_trial: str = "values",
                         sequence: int = 0, tests: Iterable[int] | None = None) -> dict:
    """Relative computation (transfer's charged backups / value iteration's backups to solve on
    the same maze, fig. 2.4) per training count, over ``tests`` (default: all): per maze, the
    mean, the median, the mean over solved runs only, and the number of unsolved runs. Mazes that
    value iteration does not solve within the budget are left out (listed)."""
    f = config.protocol.full_backup_fraction if fraction is None else fraction
    tests = list(config.tests if tests is None else tests)
    out: dict = {"n_train": list(config.train_counts), "per_maze": {}, "mean": [], "median": [], "mean_solved": [],
                 "unsolved": [], "runs": [], "vi_unsolved_mazes": []}
    rel = np.full((len(tests), len(config.train_counts)), np.nan)
    solved = np.zeros_like(rel, dtype=bool)
    for i, t in enumerate(tests):
        vi = results.get(RunSpec(test=t, method="vi", n_actions=n_actions).run_id())
        if vi is None:
            continue
        if not vi["result"]["solved"]:
            out["vi_unsolved_mazes"].append(t)
            continue
        base = vi["result"]["backups_to_solve"]
        row = []
        for j, n in enumerate(config.train_counts):
            spec = RunSpec(test=t, method="transfer", n_actions=n_actions, features=features, sequence=sequence,
                           n_train=n, full_backup_fraction=f, gpi_trial=gpi_trial)
            doc = results.get(spec.run_id())
            if doc is None:
                row.append(None)
                continue
            b, ok = charged_backups(doc)
            rel[i, j] = b / base
            solved[i, j] = ok
            row.append({"relative": round(b / base, 4), "solved": ok, "sweeps_to_solve": doc["result"]["sweeps_to_solve"],
                        "trial_reward": doc["result"]["trial_reward"]})
        out["per_maze"][str(t)] = {"vi_backups": base, "vi_sweeps": vi["result"]["sweeps_to_solve"], "transfer": row}
    for j in range(len(config.train_counts)):
        col = rel[:, j]
        have = ~np.isnan(col)
        out["runs"].append(int(have.sum()))
        out["mean"].append(round(float(col[have].mean()), 4) if have.any() else None)
        out["median"].append(round(float(np.median(col[have])), 4) if have.any() else None)
        sol = have & solved[:, j]
        out["mean_solved"].append(round(float(col[sol].mean()), 4) if sol.any() else None)
        out["unsolved"].append(int((have & ~solved[:, j]).sum()))
    return out
