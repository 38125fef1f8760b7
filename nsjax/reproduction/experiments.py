"""The thesis's experiments (sections 4.3-4.5, 6.4, 7.2 and 8.2, Tables 11-15): one row each.

``EXPERIMENTS``: the train.py flags of each, the eval.py figure that gives nsjax's number
(``Figure``), the thesis's number and where it comes from. ``TABLES`` names the groups that
``--only`` picks; ``train_flags`` gives an experiment's train.py flags for a profile (``full``:
the thesis's sizes, ``quick``: smaller, ``tiny``: the tests').

``ARMS``: the default arm (the flags above), ``thesis-code``, the same experiments with the
thesis's code's differences (``in_arm``: issue 20's code arm plus issue 36's options, the ones
that apply to the experiment's novelty mode and env), and one arm per difference alone
(``DIFFERENCE_MODE``), each in a run directory of its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass


def _rate(get: Callable[[dict], float | None]) -> Callable[[dict], float | None]:
    """Marks a figure's value as a rate (0 or 1 per seed): the report gives its exact binomial
    interval (``nsjax.analysis.stats.rate_ci``), not a bootstrap of the mean."""
    get.rate = True  # type: ignore[attr-defined]
    return get


def _median(get: Callable[[dict], float | None]) -> Callable[[dict], float | None]:
    """Marks a figure's value as one whose median over the seeds is reported (with its
    bootstrap interval, ``nsjax.analysis.stats.median_ci``)."""
    get.median = True  # type: ignore[attr-defined]
    return get


@_rate
def _solved(row: dict) -> float:
    return float(row.get("first_success_train") is not None)


@_rate
def _solved_eval(row: dict) -> float:
    return float(row.get("first_success_eval") is not None)


def _key(name: str) -> Callable[[dict], float | None]:
    def get(row: dict) -> float | None:
        v = row.get(name)
        return None if v is None else float(v)

    get.__name__ = name
    return get


@_rate
def _both_paths(row: dict) -> float:
    return float(row.get("distinct_paths_over_training") == 2)


def _above(name: str, level: float) -> Callable[[dict], float | None]:
    def get(row: dict) -> float | None:
        v = row.get(name)
        return None if v is None else float(v >= level)

    return _rate(get)


@dataclass(frozen=True)
class Figure:
    """One row of the report: what eval.py's per-seed row gives, and the thesis's number."""

    label: str  # "unique trajectories of {k} snapshots": k, eval.json's aggregate.snapshots
    value: Callable[[dict], float | None]  # eval.json's per-seed row -> the seed's value
    thesis: float | None  # the thesis's number (None: the thesis gives none, see thesis_text)
    thesis_text: str  # "8.6 of 10"
    source: str  # "Table 14"
    metric: str  # the eval.json keys it reads, for the reader

    @property
    def rate(self) -> bool:
        """Each seed's value is 0 or 1 (solved or not): an exact binomial interval."""
        return bool(getattr(self.value, "rate", False))

    @property
    def median(self) -> bool:
        """The median over the seeds, not the mean (the first success's iteration)."""
        return bool(getattr(self.value, "median", False))


@dataclass(frozen=True)
class Experiment:
    """One train.py run of the suite (all its seeds in one run directory)."""

    name: str  # the run directory's name under --out
    table: str  # what --only picks
    title: str
    flags: tuple[str, ...]  # train.py flags of the full profile
    figures: tuple[Figure, ...]
    quick: tuple[str, ...] = ()  # appended for --quick (argparse: the last flag wins)
    tiny: tuple[str, ...] = ()  # put in after the tests' sizes for --tiny
    seeds: int = 5
    quick_seeds: int = 2
    ik_sampled: int = 0  # eval.py --ik-sampled (UR5)
    robust: int = 0  # eval.py --robust N where the env allows it (a goal, a start it can move)
    threshold: float = 2.5  # eval.py --threshold
    base_seed: int | None = None  # its own --seed, named before its runs (None: the command's)
    #: whether the thesis-code arm has a run of its own (``in_arm``); False for an experiment
    #: whose thesis-code run would be another's
    thesis_code: bool = True
    arm: str = "default"  # the arm it belongs to (ARMS)
    default: str = ""  # in another arm: the default arm's experiment it mirrors
    #: the experiments whose runs it reads (``--block {out}/NAME``): trained before it, picked
    #: with it by ``--only``; ``{out}`` in ``flags`` and ``against`` is the command's --out
    needs: tuple[str, ...] = ()
    against: str = ""  # eval.py --against RUN[:POLICY,...] (``{out}`` as in flags)
    against_seed: int = 0  # eval.py --against-seed
    #: the comparison figure (``<out>/<name>.png``) its coverage curve goes into beside the
    #: others' of that name, labelled by its mode (``report.coverage_figures``); "" for none
    coverage_figure: str = ""

    def is_archive(self) -> bool:
        return any(m in self.flags for m in ("ae", "both"))


@_rate
def _best_at_goal(row: dict) -> float | None:
    best = row.get("best")
    return None if best is None or "eval_success" not in best else float(best["eval_success"] > 0)


#: the generality table's seeds, fold_in(key(GENERALITY_SEED), 0..9): named in docs/RESULTS.md
#: ("Generality") before its runs, used to choose nothing
GENERALITY_SEED = 2027
#: eval.py --robust of the generality table's runs: the best policy re-run from 32 starts
GENERALITY_ROBUST = 32

#: the generality table's tasks (docs/RESULTS.md "Generality"): each with the same thesis
#: hyperparameters; its episode length and iterations are the env's declared defaults
GENERALITY_TASKS = (
    ("maze", ("--env", "maze"), "Deceptive Maze"),
    ("ls-medium", ("--env", "ls-medium"), "Lehman-Stanley medium maze"),
    ("ls-hard", ("--env", "ls-hard"), "Lehman-Stanley hard maze"),
    (
        "mountaincar",
        ("--env", "gym:MountainCarContinuous-v0", "--success", "terminated"),
        "MountainCarContinuous (its flag)",
    ),
)
#: the novelty modes of the generality table: (mode, its flags)
GENERALITY_MODES = (
    ("none", ()),
    ("knn", ()),
    ("lstm", ()),
    ("ae", ("--policies", "2")),
    ("both", ("--policies", "2")),
)


def _generality_figures() -> tuple[Figure, ...]:
    src = "section 9.3 (not run by the thesis)"
    return (
        Figure(
            "runs solved (a training env reached the goal)",
            _solved,
            None,
            "-",
            src,
            "per_seed[].first_success_train",
        ),
        Figure(
            "runs whose best deterministic policy reaches the goal",
            _best_at_goal,
            None,
            "-",
            src,
            "per_seed[].best.eval_success",
        ),
        Figure(
            "first success (iteration, median of solved runs)",
            _median(_key("first_success_train")),
            None,
            "-",
            src,
            "per_seed[].first_success_train",
        ),
        Figure(
            f"runs whose best policy succeeds robustly (of {GENERALITY_ROBUST} starts moved "
            "0.1 mm; mazes)",
            _rate(_key("robust_best_held")),
            None,
            "-",
            src,
            "per_seed[].robust_best_held",
        ),
        Figure(
            "cells visited by the evaluation trajectories",
            _key("coverage_trajectories"),
            None,
            "-",
            src,
            "per_seed[].coverage_trajectories",
        ),
        Figure(
            "cells where episodes ended",
            _key("coverage_end_points"),
            None,
            "-",
            src,
            "per_seed[].coverage_end_points",
        ),
    )


def _generality() -> tuple[Experiment, ...]:
    """One experiment per task and mode of the generality table (10 seeds each)."""
    quick = ("--iterations", "12", "--chunk", "4") + ARCHIVE_Q
    return tuple(
        Experiment(
            f"gen-{task}-{mode}",
            "generality",
            f"{title}, {mode}",
            env + ("--novelty", mode) + extra,
            _generality_figures(),
            quick=quick,
            seeds=10,
            quick_seeds=2,
            base_seed=GENERALITY_SEED,
            thesis_code=False,  # the thesis's settings on new tasks: one arm
            robust=GENERALITY_ROBUST,
            coverage_figure=f"generality-{task}-coverage",
        )
        for task, env, title in GENERALITY_TASKS
        for mode, extra in GENERALITY_MODES
    )


UNIQUE_CONSEC = "per_seed[].unique_consecutive"


UNIQUE_LATER = "per_seed[].unique_vs_later"


UNIQUE_ALL = "per_seed[].unique_vs_all"


MAZE_Q = ("--iterations", "12", "--chunk", "4", "--n-snapshots", "4")


OPEN_Q = ("--iterations", "12", "--chunk", "4", "--n-snapshots", "10")


ARCHIVE_Q = ("--archive-batches", "15", "--archive-actors", "4")


#: the thesis's code's alpha fitness, reset rule, eq. 15 statistics and AE data (docs/THESIS.md,
#: "The thesis's text, its code, and nsjax's options"): Table 12's recipe, not the default
CODE_ARM = ("--alpha-fitness", "mixed", "--alpha-reset", "code", "--novelty-stats", "per-env")
CODE_ARM += ("--no-archive-sampled", "--no-archive-shuffle")


#: the thesis-code arm's flags (docs/THESIS.md "The thesis's code as options"), by the novelty
#: mode whose term they change and by env: the archive's (the code arm and its stream windows)
#: and the LSTM-AE's (the scored window, a fresh Adam per training call); the UR5's base and
#: collisions. The counting rules are the evaluation's, in every arm's report
ARCHIVE_STREAM = ("--archive-windows", "stream")
LSTM_WINDOW = ("--lstm-score-window", "thesis")
LSTM_ADAM = ("--lstm-optimizer", "fresh")
THESIS_CODE_ARCHIVE = CODE_ARM + ARCHIVE_STREAM
THESIS_CODE_LSTM = LSTM_WINDOW + LSTM_ADAM
THESIS_CODE_MODE = {
    "ae": THESIS_CODE_ARCHIVE,
    "lstm": THESIS_CODE_LSTM,
    "both": THESIS_CODE_ARCHIVE + THESIS_CODE_LSTM,
}
#: the arms of one difference each (issue 36: which difference moves which figure), by the
#: novelty mode it applies to; the UR5's differences are run together only (thesis-code)
DIFFERENCE_MODE = {
    "code-stats": {"ae": CODE_ARM, "both": CODE_ARM},
    "archive-stream": {"ae": ARCHIVE_STREAM, "both": ARCHIVE_STREAM},
    "lstm-window": {"lstm": LSTM_WINDOW, "both": LSTM_WINDOW},
    "lstm-adam": {"lstm": LSTM_ADAM, "both": LSTM_ADAM},
}
#: the arms of ``python -m nsjax.reproduce --arm`` (``in_arm``): the default, the thesis's
#: code (every difference that applies) and each difference alone
ARMS = ("default", "thesis-code", *DIFFERENCE_MODE)
#: an arm's run directory and experiment name: the default's with this suffix
ARM_SUFFIX = {"default": ""} | {a: f"-{a}" for a in ARMS[1:]}
THESIS_CODE_ENV = {"ur5": ("--ur5-base", "thesis", "--ur5-collision-penalty", "500")}


#: the host envs' (ur5, walker) quick profile: 2 policies of 2 short iterations
HOST_Q = ("--iterations", "2", "--chunk", "2", "--policies", "2", "--n-steps", "128")
HOST_Q += ("--n-envs", "4", "--n-eval-episodes", "2", "--archive-batches", "4")
HOST_Q += ("--archive-actors", "2", "--n-snapshots", "2")


#: Tables 13-15's three counts of unique trajectories (``nsjax.analysis.metrics``), each a row:
#: the eval.json key, its label, the metric. Which rule produced each of the thesis's tables is
#: not stated; its ``maze_test.py`` counts by the consecutive rule, with the later-only all-pairs
#: rule commented out beside it (issue 36)
UNIQUE_COUNTS = (
    ("unique_consecutive", "consecutive", UNIQUE_CONSEC),
    ("unique_vs_later", "vs later, all pairs", UNIQUE_LATER),
    ("unique_vs_all", "vs all", UNIQUE_ALL),
)


def _unique_rows(label: str, thesis: float, text: str, source: str) -> tuple[Figure, ...]:
    """The three counts' rows of a Tables 13-15 experiment, the same thesis number beside each:
    ``label`` is "unique trajectories of {k} snapshots" or its policies' form."""
    return tuple(
        Figure(f"{label} ({rule})", _key(key), thesis, text, source, metric)
        for key, rule, metric in UNIQUE_COUNTS
    )


#: Table 12's count over the models the thesis's code saves (the default's and the code arm's row)
TABLE12_THESIS_MODELS = Figure(
    "distinct successful paths of 2, the thesis's models (each policy's final, best, fastest "
    "and last goal-reaching)",
    _key("distinct_paths_thesis"),
    1.6,
    "1.6 of 2",
    "Table 12, the models the thesis's code saves",
    "per_seed[].distinct_paths_thesis",
)


SNAPSHOTS = "unique trajectories of {k} snapshots"
POLICIES = "unique final trajectories of {k} policies"


EXPERIMENTS: tuple[Experiment, ...] = (
    # -- Deceptive Maze: fitness only against the LSTM-AE (section 7.2, figures 30-33)
    Experiment(
        "maze-none",
        "maze-lstm",
        "Deceptive Maze, fitness only",
        ("--env", "maze", "--novelty", "none"),
        (
            Figure(
                "runs solved (a training env reached the goal)",
                _solved,
                0.0,
                "0 of 5",
                "section 7.2, fig. 30",
                "per_seed[].first_success_train",
            ),
            Figure(
                "runs solved by the deterministic policy",
                _solved_eval,
                0.0,
                "0 of 5",
                "section 7.2",
                "per_seed[].first_success_eval",
            ),
        ),
        quick=MAZE_Q,
    ),
    Experiment(
        "maze-lstm",
        "maze-lstm",
        "Deceptive Maze, LSTM-AE",
        ("--env", "maze", "--novelty", "lstm"),
        (
            Figure(
                "runs solved (a training env reached the goal)",
                _solved,
                1.0,
                "every run",
                "section 7.2, fig. 31",
                "per_seed[].first_success_train",
            ),
            Figure(
                "runs solved by the deterministic policy",
                _solved_eval,
                None,
                "(not counted)",
                "section 7.2",
                "per_seed[].first_success_eval",
            ),
            Figure(
                "first success (iteration, solved runs)",
                _key("first_success_train"),
                None,
                "often within 20",
                "section 7.2, fig. 33",
                "per_seed[].first_success_train",
            ),
        ),
        quick=MAZE_Q,
    ),
    # -- Open Maze, unique intermediate trajectories (Table 14, Table 15's on-policy rows)
    Experiment(
        "open-none-fit",
        "open-unique",
        "Open Maze, fitness only",
        ("--env", "open-maze", "--novelty", "none"),
        _unique_rows(SNAPSHOTS, 3.0, "3.0 of 10", "Tables 14, 15"),
        quick=OPEN_Q,
    ),
    Experiment(
        "open-lstm-nofit",
        "open-unique",
        "Open Maze, LSTM-AE",
        ("--env", "open-maze", "--novelty", "lstm", "--no-fitness"),
        _unique_rows(SNAPSHOTS, 8.6, "8.6 of 10", "Tables 14, 15"),
        quick=OPEN_Q,
    ),
    Experiment(
        "open-lstm-fit",
        "open-unique",
        "Open Maze, LSTM-AE + fitness",
        ("--env", "open-maze", "--novelty", "lstm"),
        _unique_rows(SNAPSHOTS, 5.4, "5.4 of 10", "Tables 14, 15"),
        quick=OPEN_Q,
    ),
    # -- Open Maze with the archive, 10 policies (Tables 13, 15)
    *(
        Experiment(
            f"open-{mode}-{'fit' if fit else 'nofit'}-p10",
            "open-archive",
            title,
            ("--env", "open-maze", "--novelty", mode, "--policies", "10")
            + (() if fit else ("--no-fitness",)),
            _unique_rows(POLICIES, thesis, f"{thesis} of 10", source),
            quick=("--iterations", "8", "--chunk", "4", "--policies", "3") + ARCHIVE_Q,
        )
        for mode, fit, title, thesis, source in (
            ("ae", False, "Open Maze, linear-AE archive", 9.6, "Tables 13, 15"),
            ("ae", True, "Open Maze, linear-AE archive + fitness", 9.6, "Tables 13, 15"),
            ("both", False, "Open Maze, archive + LSTM-AE", 9.8, "Table 15"),
            ("both", True, "Open Maze, archive + LSTM-AE + fitness", 8.8, "Table 15"),
        )
    ),
    # -- Deceptive Maze, archive, 5 policies (Table 12)
    Experiment(
        "maze-ae-p5",
        "maze-ae",
        "Deceptive Maze, linear-AE archive, 5 policies",
        ("--env", "maze", "--novelty", "ae", "--policies", "5"),
        (
            Figure(
                "distinct successful paths of 2, the final policies",
                _key("distinct_paths"),
                1.6,
                "1.6 of 2",
                "Table 12",
                "per_seed[].distinct_paths",
            ),
            Figure(
                "distinct successful paths of 2, each policy's best iteration",
                _key("distinct_paths_best"),
                1.6,
                "1.6 of 2",
                "Table 12",
                "per_seed[].distinct_paths_best",
            ),
            TABLE12_THESIS_MODELS,
        ),
        quick=("--iterations", "8", "--chunk", "4", "--policies", "3") + ARCHIVE_Q,
    ),
    # -- the same with the thesis's code's alpha, statistics and AE data (issue 20's code arm)
    Experiment(
        "maze-ae-p5-code",
        "maze-ae",
        "Deceptive Maze, linear-AE archive, 5 policies, the thesis's code's alpha, statistics "
        "and AE data",
        ("--env", "maze", "--novelty", "ae", "--policies", "5") + CODE_ARM,
        (TABLE12_THESIS_MODELS,),
        quick=("--iterations", "8", "--chunk", "4", "--policies", "3") + ARCHIVE_Q,
        thesis_code=False,  # its thesis-code run is maze-ae-p5's (the same flags)
    ),
    # -- Deceptive Maze, archive + LSTM-AE, 2 policies (section 8.2)
    Experiment(
        "maze-both-p2",
        "maze-both",
        "Deceptive Maze, archive + LSTM-AE, 2 policies",
        ("--env", "maze", "--novelty", "both", "--policies", "2"),
        (
            Figure(
                "runs whose evaluation episodes found both paths",
                _both_paths,
                1.0,
                "all runs",
                "section 8.2, fig. 36",
                "per_seed[].distinct_paths_over_training",
            ),
            Figure(
                "distinct successful paths of 2, the final policies",
                _key("distinct_paths"),
                2.0,
                "both paths in all runs",
                "section 8.2",
                "per_seed[].distinct_paths",
            ),
        ),
        quick=("--iterations", "10", "--chunk", "5") + ARCHIVE_Q,
    ),
    # -- UR5, archive, 8 policies (Table 11)
    Experiment(
        "ur5-ae-p8",
        "ur5",
        "UR5 reach, linear-AE archive, 8 policies",
        # float32: the precision Table 11's 5 h run was made in, before bfloat16 became auto's
        # choice on a CPU with AMX (its config must match for the run to be reused)
        ("--env", "ur5", "--novelty", "ae", "--policies", "8", "--archive-precision", "float32"),
        (
            Figure(
                "IK configurations of 8 reached by the snapshots",
                _key("distinct_ik_configurations"),
                3.8,
                "3.8 of 8",
                "Table 11",
                "per_seed[].distinct_ik_configurations",
            ),
            Figure(
                "IK configurations of 8, with 8 sampled episodes per snapshot",
                _key("distinct_ik_configurations_sampled"),
                None,
                "(not counted)",
                "Table 11",
                "per_seed[].distinct_ik_configurations_sampled",
            ),
            Figure(
                "IK configurations of 8, the thesis's models (each policy's best, fastest and "
                "last goal-reaching, its last pose)",
                _key("distinct_ik_configurations_models"),
                3.8,
                "3.8 of 8",
                "Table 11, the models the thesis's code saves",
                "per_seed[].distinct_ik_configurations_models",
            ),
        ),
        quick=HOST_Q,
        quick_seeds=1,
        ik_sampled=8,
        threshold=0.25,
    ),
    # -- BipedalWalker, archive, 4 policies (sections 4.1, 6.4 "Bipedal Walker")
    Experiment(
        "walker-ae-p4",
        "walker",
        "BipedalWalker, linear-AE archive, 4 policies",
        ("--env", "walker", "--novelty", "ae", "--policies", "4"),
        (
            Figure(
                "best evaluation return",
                _key("eval_return_best"),
                None,
                "some policies complete the 300 challenge",
                "section 6.4",
                "per_seed[].eval_return_best",
            ),
            Figure(
                "distinct final hull paths of {k} policies (vs all)",
                _key("unique_vs_all"),
                None,
                "a run finds at least 2 novel, up to 9 distinct behaviours",
                "section 6.4",
                UNIQUE_ALL,
            ),
        ),
        seeds=2,
        quick=HOST_Q,
        quick_seeds=1,
    ),
    # -- Swimmer: fitness only, and 4 novel policies after it (section 6.4, fig. 16)
    Experiment(
        "swimmer-none",
        "swimmer",
        "Swimmer, fitness only",
        ("--env", "swimmer", "--novelty", "none"),
        (
            Figure(
                "best evaluation return",
                _key("eval_return_best"),
                100.0,
                "just above 100",
                "section 6.4, fig. 16",
                "per_seed[].eval_return_best",
            ),
        ),
        quick=("--iterations", "10", "--chunk", "5", "--n-snapshots", "2"),
    ),
    Experiment(
        "swimmer-ae-p5",
        "swimmer",
        "Swimmer, linear-AE archive, 5 policies",
        ("--env", "swimmer", "--novelty", "ae", "--policies", "5"),
        (
            Figure(
                "best evaluation return",
                _key("eval_return_best"),
                220.0,
                "about 220 (a novel policy, about 1 run in 4)",
                "section 6.4, fig. 16",
                "per_seed[].eval_return_best",
            ),
            Figure(
                "runs whose best return is 200 or more",
                _above("eval_return_best", 200.0),
                0.25,
                "about 1 in 4",
                "section 6.4",
                "per_seed[].eval_return_best",
            ),
        ),
        quick=("--iterations", "4", "--chunk", "4", "--policies", "2", "--n-snapshots", "2")
        + ARCHIVE_Q,
    ),
)
EXPERIMENTS += _generality()


#: the selection table's sources and seeds (docs/RESULTS.md "Selection and mimicry", declared
#: before its runs): the source runs' seeds, and the evaluation seeds of the new runs
SELECTION_SOURCE_SEED = {"maze": 2030, "swimmer": 2031}
SELECTION_SEED = {"maze": 2028, "swimmer": 2029}
#: the maze source's seed and its archived policies of each path, by the declared rule (the
#: lowest source seed whose archived policies 0 and 1 reach the goal by the left and the right
#: path at their best iterations), read from sel-maze-source's eval.py before the runs that
#: use them (2026-12-24: seed 0, policy 0 left at its best iteration 25, policy 1 right at
#: 197); the left one is blocked
MAZE_SOURCE = {"seed": 0, "left": 0, "right": 1}


def _sel_path(group: str, which: str, inside: bool) -> Callable[[dict], float | None]:
    """The first policy's ``which`` ("final", "best") trajectory reaches the goal by a path
    that is (``inside``) or is not one of ``group``'s chosen policies' paths."""

    def get(row: dict) -> float | None:
        sel = row.get("selection")
        if sel is None or sel.get(f"{which}_paths") is None:
            return None
        path, chosen = sel[f"{which}_paths"][0], sel[group][f"{which}_in_chosen"][0]
        return float(path != "none" and chosen == inside)

    return _rate(get)


def _sel_dist(
    group: str, k: int | None = None, which: str = "final"
) -> Callable[[dict], float | None]:
    """The mean over the seed's policies of the Frechet distance of its ``which`` ("final",
    "best") trajectory to ``group``'s chosen policy ``k`` (None: the nearest chosen one)."""

    def get(row: dict) -> float | None:
        sel = row.get("selection")
        if sel is None:
            return None
        d = [min(p) if k is None else p[k] for p in sel[group][which]]
        return sum(d) / len(d)

    return get


def _selection() -> tuple[Experiment, ...]:
    """The selection table: maze --block and --mimic, Swimmer --block, each beside the run
    without it measured against the same policies (``eval.py --against``)."""
    src = "section 9.3 (not built by the thesis)"
    fig = lambda label, value, metric: Figure(label, value, None, "-", src, metric)
    k, left, right = MAZE_SOURCE["seed"], MAZE_SOURCE["left"], MAZE_SOURCE["right"]
    maze_src, sw_src = "{out}/sel-maze-source", "{out}/sel-swimmer-source"
    sel_q = ("--iterations", "12", "--chunk", "4") + ARCHIVE_Q

    def block_figs(group: str) -> tuple[Figure, ...]:
        return (
            fig(
                "runs whose final policy reaches the goal by a path no blocked policy took",
                _sel_path(group, "final", False),
                f"selection.per_seed[].{group}",
            ),
            fig(
                "runs whose best policy reaches the goal by a path no blocked policy took",
                _sel_path(group, "best", False),
                f"selection.per_seed[].{group}",
            ),
            fig(
                "Frechet distance to the nearest blocked policy (final, m)",
                _sel_dist(group),
                f"selection.per_seed[].{group}.final",
            ),
            fig(
                "Frechet distance to the nearest blocked policy (best, m)",
                _sel_dist(group, None, "best"),
                f"selection.per_seed[].{group}.best",
            ),
        )

    def mimic_figs(group: str, side: str, j: int | None) -> tuple[Figure, ...]:
        out: tuple[Figure, ...] = ()
        for which in ("final", "best"):
            inside = _sel_path(group, which, True) if j is None else _sel_side(side, which)
            out += (
                fig(
                    f"runs whose {which} policy reaches the goal by the {side} path",
                    inside,
                    f"selection.per_seed[].{which}_paths",
                ),
                fig(
                    f"Frechet distance to the chosen {side} policy ({which}, m)",
                    _sel_dist(group, j, which),
                    f"selection.per_seed[].{group}.{which}",
                ),
            )
        return out

    maze = ("--env", "maze")
    new = dict(seeds=10, quick_seeds=2, base_seed=SELECTION_SEED["maze"], thesis_code=False)
    at_k = ("--source-seed", str(k))
    exps = [
        Experiment(
            "sel-maze-source",
            "selection",
            "Deceptive Maze, the source (both, 3 policies, AEs of the best actors)",
            maze + ("--novelty", "both", "--policies", "3", "--archive-from", "best"),
            (
                fig(
                    "distinct paths of the policies' best iterations",
                    _key("distinct_paths_best"),
                    "per_seed[].distinct_paths_best",
                ),
            ),
            quick=sel_q,
            tiny=("--policies", "3"),  # an archive of 2 AEs at the tests' sizes too
            seeds=4,
            quick_seeds=1,
            base_seed=SELECTION_SOURCE_SEED["maze"],
            thesis_code=False,
        ),
        Experiment(
            "sel-maze-block",
            "selection",
            "Deceptive Maze, both --block the source's left policy",
            maze + ("--novelty", "both", "--policies", "1", "--block", f"{maze_src}:{left}") + at_k,
            block_figs("block"),
            quick=sel_q,
            needs=("sel-maze-source",),
            **new,
        ),
        Experiment(
            "sel-maze-noblock",
            "selection",
            "Deceptive Maze, both without --block",
            maze + ("--novelty", "both", "--policies", "1"),
            block_figs("against"),
            quick=sel_q,
            needs=("sel-maze-source",),
            against=f"{maze_src}:{left}",
            against_seed=k,
            **new,
        ),
    ]
    for side, p in (("left", left), ("right", right)):
        exps.append(
            Experiment(
                f"sel-maze-mimic-{side}",
                "selection",
                f"Deceptive Maze, --mimic the {side} policy",
                maze + ("--novelty", "mimic", "--mimic", f"{maze_src}:{p}") + at_k,
                mimic_figs("mimic", side, None),
                quick=sel_q,
                tiny=("--window", "8", "--archive-hidden", "16", "8"),  # the source's AE
                needs=("sel-maze-source",),
                **new,
            )
        )
    exps.append(
        Experiment(
            "sel-maze-none",
            "selection",
            "Deceptive Maze, fitness only",
            maze + ("--novelty", "none"),
            mimic_figs("against", "left", 0) + mimic_figs("against", "right", 1),
            quick=sel_q,
            needs=("sel-maze-source",),
            against=f"{maze_src}:{left},{right}",
            against_seed=k,
            **new,
        )
    )
    sw = ("--env", "swimmer", "--novelty", "ae", "--policies", "3")
    sw_new = dict(seeds=2, quick_seeds=1, base_seed=SELECTION_SEED["swimmer"], thesis_code=False)
    sw_q = ("--iterations", "4", "--chunk", "4", "--n-snapshots", "2") + ARCHIVE_Q
    dist = lambda g: (
        fig(
            "Frechet distance to the nearest blocked policy (final)",
            _sel_dist(g),
            f"selection.per_seed[].{g}.final",
        ),
    )
    exps += [
        Experiment(
            "sel-swimmer-source",
            "selection",
            "Swimmer, the source (ae, 4 policies)",
            ("--env", "swimmer", "--novelty", "ae", "--policies", "4"),
            (
                fig(
                    "return of the final policy",
                    _key("eval_return_final"),
                    "per_seed[].eval_return_final",
                ),
            ),
            quick=sw_q,
            seeds=1,
            quick_seeds=1,
            base_seed=SELECTION_SOURCE_SEED["swimmer"],
            thesis_code=False,
        ),
        Experiment(
            "sel-swimmer-block",
            "selection",
            "Swimmer, ae --block the source's 3 AEs",
            sw + ("--block", sw_src),
            dist("block"),
            quick=sw_q,
            needs=("sel-swimmer-source",),
            **sw_new,
        ),
        Experiment(
            "sel-swimmer-noblock",
            "selection",
            "Swimmer, ae without --block",
            sw,
            dist("against"),
            quick=sw_q,
            needs=("sel-swimmer-source",),
            against=sw_src,
            **sw_new,
        ),
    ]
    return tuple(exps)


def _sel_side(side: str, which: str = "final") -> Callable[[dict], float | None]:
    """The ``which`` ("final", "best") policy reaches the goal by ``side`` ("left", "right")."""

    def get(row: dict) -> float | None:
        paths = (row.get("selection") or {}).get(f"{which}_paths")
        return None if paths is None else float(paths[0] == side)

    return _rate(get)


EXPERIMENTS += _selection()


TABLES: dict[str, str] = {
    "maze-lstm": "Deceptive Maze: fitness only against the LSTM-AE (section 7.2, figures 30-33)",
    "open-unique": "Open Maze: unique intermediate trajectories (Table 14; Table 15's rows)",
    "open-archive": "Open Maze with the between-policy archive, 10 policies (Tables 13, 15)",
    "maze-ae": "Deceptive Maze, archive, 5 policies: distinct successful paths (Table 12)",
    "maze-both": "Deceptive Maze, archive + LSTM-AE, 2 policies: both paths (section 8.2)",
    "ur5": "UR5 reach: inverse-kinematics configurations (Table 11)",
    "walker": "BipedalWalker (sections 4.1, 6.4)",
    "swimmer": "Swimmer (section 6.4, figure 16)",
    "generality": "Generality: four deceptive tasks, five modes, the same settings (section 9.3)",
    "selection": "Selection and mimicry: --block and --mimic against the same runs without (9.3)",
}


#: the tests' sizes (tests/conftest.py TINY, AE_TINY): seconds of compute per run
TINY = ("--iterations", "4", "--chunk", "2", "--n-envs", "2", "--n-steps", "32")
TINY += ("--n-eval-episodes", "2", "--n-snapshots", "2", "--ae-train-steps", "2")


AE_TINY = ("--policies", "2", "--window", "8", "--archive-hidden", "16", "8")
AE_TINY += ("--archive-batches", "4", "--archive-batch-size", "16", "--archive-actors", "2")


def _groups(flags: Sequence[str]) -> list[list[str]]:
    """``["--a", "1", "--b", "2", "3"]`` -> ``[["--a", "1"], ["--b", "2", "3"]]``."""
    out: list[list[str]] = []
    for f in flags:
        if f.startswith("--") or not out:
            out.append([f])
        else:
            out[-1].append(f)
    return out


def override(flags: Sequence[str], extra: Sequence[str]) -> list[str]:
    """``flags`` with ``extra``'s flags put in: a flag already there takes ``extra``'s values in
    its place (so a command never names a flag twice), a new one is appended."""
    groups = _groups(flags)
    for g in _groups(extra):
        at = [i for i, h in enumerate(groups) if h[0] == g[0]]
        if at:
            groups[at[0]] = g
        else:
            groups.append(g)
    return [f for g in groups for f in g]


def _value(flags: Sequence[str], name: str) -> str | None:
    """The value of flag ``name`` in ``flags`` (None when absent)."""
    for g in _groups(flags):
        if g[0] == name and len(g) > 1:
            return g[1]
    return None


def mode_label(exp: Experiment) -> str:
    """``exp``'s novelty mode as a figure's label (``ae``, ``ae, 2 policies``)."""
    mode, policies = _value(exp.flags, "--novelty") or "none", _value(exp.flags, "--policies")
    return mode if policies in (None, "1") else f"{mode}, {policies} policies"


def thesis_code_flags(exp: Experiment) -> tuple[str, ...]:
    """The thesis-code arm's flags that apply to ``exp``: its novelty mode's and its env's."""
    mode, env = _value(exp.flags, "--novelty"), _value(exp.flags, "--env")
    return THESIS_CODE_MODE.get(mode or "", ()) + THESIS_CODE_ENV.get(env or "", ())


def arm_flags(exp: Experiment, arm: str) -> tuple[str, ...]:
    """The flags ``arm`` puts into ``exp``: ``thesis_code_flags`` for ``thesis-code``, the one
    difference of the others where it applies to its novelty mode (``DIFFERENCE_MODE``)."""
    if arm == "thesis-code":
        return thesis_code_flags(exp)
    return DIFFERENCE_MODE[arm].get(_value(exp.flags, "--novelty") or "", ())


def in_arm(exp: Experiment, arm: str) -> Experiment | None:
    """``exp`` in ``arm``: itself in the default arm; in another the same experiment with
    ``arm_flags`` put in, named (and stored) with ``ARM_SUFFIX``; None when none applies
    (fitness alone, an ``lstm`` run in an archive arm) or its run would be another's
    (``Experiment.thesis_code``)."""
    if arm not in ARMS:
        raise ValueError(f"--arm {arm}: choose one of {', '.join(ARMS)}")
    if arm == "default":
        return exp
    extra = arm_flags(exp, arm)
    if not extra or not exp.thesis_code:
        return None
    return dataclasses.replace(
        exp,
        name=exp.name + ARM_SUFFIX[arm],
        flags=tuple(override(exp.flags, extra)),
        arm=arm,
        default=exp.name,
    )


def train_flags(
    exp: Experiment, profile: str, seeds: int | None, seed: int, out: str = "{out}"
) -> list[str]:
    """The train.py flags of ``exp`` in ``profile`` (without its own --out; ``out``: the
    command's --out, for the runs it ``needs``)."""
    n = seeds or (exp.quick_seeds if profile in ("quick", "tiny") else exp.seeds)
    seed = seed if exp.base_seed is None else exp.base_seed
    flags = list(exp.flags)
    if profile == "quick":
        flags = override(flags, exp.quick)
    elif profile == "tiny":
        flags = override(flags, TINY + (AE_TINY if exp.is_archive() else ()) + exp.tiny)
    flags = [f.replace("{out}", str(out)) for f in flags]
    return flags + ["--seeds", str(n), "--seed", str(seed)]


def arm_experiments() -> dict[str, Experiment]:
    """Every experiment in an arm other than the default, by its name (``<name>-<arm>``):
    ``--only`` takes one to train that arm's run alone."""
    armed = (in_arm(e, a) for e in EXPERIMENTS for a in ARMS[1:])
    return {x.name: x for x in armed if x is not None}


def with_needs(chosen: Sequence[Experiment]) -> list[Experiment]:
    """``chosen`` and every experiment they need (``Experiment.needs``), in the table's order."""
    names = {e.name for e in chosen}
    grew = True
    while grew:
        need = {n for e in EXPERIMENTS if e.name in names for n in e.needs} - names
        names |= need
        grew = bool(need)
    return [e for e in EXPERIMENTS if e.name in names]


#: the suite's estimate of a run not yet started (``expected_wall``): microseconds per env step
#: of the env, plus those of the novelty, and seconds of compile (the suite's cache shares most).
#: From the walls of the full report of 2026-12-15 (docs/REPRODUCTION.json, the 2-core CPU)
#: over their env steps: the mazes 21-24 us a step with fitness alone, 42-48 with the LSTM-AE,
#: 44-60 with the archive, 57-64 with both; the swimmer 106; the walker and UR5 396 and 463
#: with the archive. ``tests/test_reproduce.py`` holds them to that report within 1.6x.
STEP_US = {"maze": 22.0, "open-maze": 22.0, "swimmer": 100.0, "walker": 370.0, "ur5": 440.0}
#: not measured yet by a full report: the Lehman-Stanley mazes step as the maze
#: (docs/BENCHMARKS.md), MountainCar on the host adapter at its 6,600 steps/s (docs/ENVS.md)
STEP_US.update({"ls-medium": 24.0, "ls-hard": 22.0, "gym:MountainCarContinuous-v0": 150.0})
NOVELTY_US = {"none": 0.0, "knn": 5.0, "lstm": 23.0, "ae": 28.0, "both": 40.0}
COMPILE_S = 10.0
