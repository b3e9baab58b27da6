"""A tuning study and its driver (``trapctl tune``).

A :class:`Study` fixes everything that decides its result: the controller variant and its
default block, the training and held-out specs, the search space, the objective, the sampler
and its seed, the budget of trials and the batch size. :func:`run_tune` runs it:

1. With ``objective="gap"``, each spec's whole-run optimum is solved once, on the executor.
2. Trial 0 holds the default parameters (``enqueue_trial``, when they lie in the space), so the
   best trial is never worse than the defaults on the objective, by construction.
3. **A fixed batch schedule**: ``batch`` trials are asked from Optuna (ask/tell), all of their
   runs (one summary-only run per trial and training spec, :func:`trapctl.sweep.executors.run_one`)
   go to the executor at once, and the trials are told in trial order once the batch is done.
   What Optuna sees therefore never depends on which run finishes first, so the same study
   gives the same trials with 1 worker, 2 workers or Ray. The batch size is the study's, not
   the executor's.
4. The best trial (least objective, the lowest number on a tie) is the tuned block; it and the
   defaults are run on the held-out specs; the folder is written and placed.

**Resume.** Optuna is replayed, not restored: a fresh study with the same sampler and seed is
asked the same batches again, and every trial trials.csv records is told its recorded result
instead of being run (its parameters must come out equal, or the replay is refused). The
sampler's state (TPE's random stream, CMA-ES's generations) is then exactly that of the
uninterrupted study, so the resumed study ends in the same trials.csv.

**Interruption.** On Ctrl-C or SIGTERM the finished trials (every training run of a trial done)
are placed as a tune folder without its end (:mod:`trapctl.tune.store`); :func:`run_tune`
returns with ``interrupt`` set. With no trial finished nothing is written and the exception
goes on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trapctl.errors import OutputError, RunError, SpecError, one_line
from trapctl.folders import atomic_write, placed_folder
from trapctl.sweep.executors import CONNECT_TIMEOUT_S, Task, batch_size, batches, cap_workers, execute, usable_cores
from trapctl.tune.space import Space, check_space, continuous, distributions, field_value, with_params
from trapctl.tune.store import (
    BEST_FILE,
    DEFAULT_ROOT,
    FAIL,
    FORMAT,
    FORMAT_KEY,
    HISTORY_FILE,
    OK,
    OPTIMA_FILE,
    REPORT_FILE,
    RESULTS_FILE,
    SPECS_DIR,
    STUDY_FILE,
    TIMING_FILE,
    TRIALS_FILE,
    TUNE_FOLDER,
    Trial,
    best_text,
    dumps_json,
    read_study_document,
    read_trials,
    trials_text,
    tuned_label,
)

if TYPE_CHECKING:
    from trapctl.spec import Experiment

__all__ = [
    "OBJECTIVES",
    "SAMPLERS",
    "DEFAULT_TRIALS",
    "DEFAULT_BATCH",
    "MAX_TRIALS",
    "Study",
    "TuneResult",
    "Progress",
    "require_optuna",
    "make_study",
    "study_from_document",
    "run_tune",
    "resume_tune",
    "best_trial",
]

OBJECTIVES = ("ise", "gap")
SAMPLERS = ("tpe", "cmaes")
DEFAULT_TRIALS = 40
DEFAULT_BATCH = 8
MAX_TRIALS = 10_000
MAX_SEED = 2**32 - 1  # Optuna's samplers seed numpy's RandomState
#: ``progress(phase, done, total, best)``: phase ``optima``, ``trials`` or ``evaluation``;
#: ``best`` the least objective so far (trials only).
Progress = Callable[[str, int, int, "float | None"], None]


def require_optuna() -> Any:
    """Optuna, or one line naming the extra to install."""
    try:
        import optuna
    except ImportError:
        raise SpecError("trapctl tune needs Optuna: pip install 'trapctl[tune]'") from None
    return optuna


@dataclass(frozen=True)
class Study:
    """Everything that decides a study's result (see the module's docstring)."""

    variant: str
    train: tuple[Experiment, ...]
    holdout: tuple[Experiment, ...]
    space: Space
    base: dict[str, Any]
    objective: str = "ise"
    sampler: str = "tpe"
    seed: int = 0
    trials: int = DEFAULT_TRIALS
    batch: int = DEFAULT_BATCH

    @property
    def names(self) -> list[str]:
        """The training specs' names (trials.csv's ``ise:<name>`` columns)."""
        return [e.name for e in self.train]

    def default_params(self) -> dict[str, Any]:
        """The default block's value of every tuned field."""
        return {d.path: field_value(self.base, d.path) for d in self.space}

    def default_in_space(self) -> bool:
        """The defaults are a point of the space: trial 0 holds them."""
        defaults = self.default_params()
        return all(d.contains(defaults[d.path]) for d in self.space)

    def block(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The controller block of a trial's parameters."""
        return with_params(self.base, params)

    def document(self) -> dict[str, Any]:
        """study.yaml: what :func:`study_from_document` rebuilds the study from."""
        from trapctl.tune.space import space_document
        from trapctl.version import __version__

        return {
            FORMAT_KEY: FORMAT,
            "controller": self.variant,
            "objective": self.objective,
            "sampler": self.sampler,
            "seed": self.seed,
            "trials": self.trials,
            "batch": self.batch,
            "space": space_document(self.space),
            "default": self.base,
            "train": [e.model_dump(mode="json") for e in self.train],
            "holdout": [e.model_dump(mode="json") for e in self.holdout],
            "versions": {"trapctl": __version__, "optuna": _optuna_version()},
        }


def _optuna_version() -> str:
    return str(require_optuna().__version__)


def _with_block(experiment: Experiment, block: Mapping[str, Any], source: str) -> Experiment:
    from trapctl.spec import parse_spec

    return parse_spec({**experiment.model_dump(mode="json"), "controller": dict(block)}, source)


def make_study(
    train: Sequence[Experiment],
    variant: str,
    *,
    holdout: Sequence[Experiment] = (),
    space: Space | None = None,
    space_source: str | None = None,
    objective: str = "ise",
    sampler: str = "tpe",
    seed: int = 0,
    trials: int = DEFAULT_TRIALS,
    batch: int = DEFAULT_BATCH,
) -> Study:
    """A study, every input checked before anything runs (one :class:`SpecError` otherwise).

    The default block is the first training spec's controller block when it is ``variant``
    (so a spec can set what is not tuned, e.g. a plugin's target), else the variant's
    defaults. ``space`` (default: the variant's declared space) replaces the default whole;
    ``space_source`` names it in messages (the ``--space`` file).
    """
    from trapctl.spec import controller_variants, parse_spec
    from trapctl.tune.space import declared_space

    require_optuna()
    if not train:
        raise SpecError("tune: give at least one training spec")
    if variant not in controller_variants():
        raise SpecError(f"--controller {variant}: unknown variant; expected one of {', '.join(controller_variants())}")
    if objective not in OBJECTIVES:
        raise SpecError(f"--objective {objective}: expected one of {', '.join(OBJECTIVES)}")
    if sampler not in SAMPLERS:
        raise SpecError(f"--sampler {sampler}: expected one of {', '.join(SAMPLERS)}")
    if not 1 <= trials <= MAX_TRIALS:
        raise SpecError(f"--trials {trials}: expected 1 to {MAX_TRIALS}")
    if not 1 <= batch <= MAX_TRIALS:
        raise SpecError(f"--batch {batch}: expected 1 to {MAX_TRIALS}")
    if not 0 <= seed <= MAX_SEED:
        raise SpecError(f"--seed {seed}: expected 0 to {MAX_SEED}")
    seen: dict[str, str] = {}
    for role, specs in (("training", train), ("held-out", holdout)):
        for e in specs:
            if e.name in seen:
                raise SpecError(
                    f"two specs are named {e.name!r} ({seen[e.name]} and {role}); each names its "
                    f"specs/<name>.yaml and its trials.csv column: give them distinct names"
                )
            seen[e.name] = role
    if train[0].controller.variant == variant:  # the spec's block sets what is not tuned (a plugin's target)
        base = train[0].controller.model_dump(mode="json")
    else:
        base = parse_spec(
            {**train[0].model_dump(mode="json"), "controller": {"variant": variant}}, f"--controller {variant}"
        ).controller.model_dump(mode="json")
    if space is None:
        space, space_source = declared_space(base)
    source = space_source or "--space"

    def validate(block: dict[str, Any], label: str) -> None:
        """Refuse a value of a field; a rule between fields (C1's k_min <= k_max, a model-level
        error) is left to the trials, where a draw that breaks it is a failed trial."""
        from pydantic import ValidationError

        from trapctl.spec import Experiment, format_validation_error

        try:
            Experiment.model_validate({**train[0].model_dump(mode="json"), "controller": block})
        except ValidationError as err:
            # ("controller", variant, field, …), or a plugin's Params refusing one of its fields
            fields = [
                e
                for e in err.errors()
                if len(e["loc"]) > 2 or str((e.get("ctx") or {}).get("field", "")).startswith("controller.params.")
            ]
            if fields:
                raise SpecError(format_validation_error(err, label)) from None

    check_space(space, base, validate, source)
    if sampler == "cmaes" and not continuous(space):
        other = next(d for d in space if not continuous((d,)))
        raise SpecError(
            f"--sampler cmaes: CMA-ES searches continuous ranges only, and {other.path} is {other.text()}; "
            "use --sampler tpe, or a --space of float ranges"
        )
    return Study(variant, tuple(train), tuple(holdout), space, base, objective, sampler, seed, trials, batch)


def study_from_document(data: Mapping[str, Any], source: str) -> Study:
    """The study a study.yaml records (specs re-validated; the recorded default block kept)."""
    from trapctl.spec import parse_spec
    from trapctl.tune.space import space_from_document

    try:
        variant = str(data["controller"])
        train = [parse_spec(s, f"{source}: train[{i}]") for i, s in enumerate(data["train"])]
        holdout = [parse_spec(s, f"{source}: holdout[{i}]") for i, s in enumerate(data["holdout"])]
        space = space_from_document(data["space"], f"{source}: space")
        base = data["default"]
        kwargs = {k: data[k] for k in ("objective", "sampler", "seed", "trials", "batch")}
    except (KeyError, TypeError) as exc:
        raise SpecError(f"{source}: not a complete study ({one_line(exc)} missing or wrong)") from None
    study = make_study(train, variant, holdout=holdout, space=space, space_source=f"{source}: space", **kwargs)
    _with_block(train[0], base, f"{source}: default")  # the recorded defaults still validate
    return replace(study, base=dict(base))


@dataclass(frozen=True)
class TuneResult:
    """What :func:`run_tune` did.

    Attributes
    ----------
    path : the tune folder (placed; with ``interrupt``, holding the finished trials only).
    study : the study.
    trials : every finished trial, by number.
    best : the best trial (None when no trial succeeded, or interrupted).
    rows : default vs tuned on every spec (the report's table; empty unless complete).
    complete : every trial and the evaluation done.
    interrupt : the Ctrl-C or SIGTERM that stopped the study (the folder keeps its trials).
    resumed : trials taken from the folder (``--resume``), not run again.
    runs : simulations run by this call (optima included).
    wall_s : wall time of this call, s.
    workers : the worker processes used.
    """

    path: Path
    study: Study
    trials: list[Trial]
    best: Trial | None
    rows: list[dict[str, Any]]
    complete: bool
    interrupt: KeyboardInterrupt | None
    resumed: int
    runs: int
    wall_s: float
    workers: int

    @property
    def failed(self) -> int:
        return sum(t.status != OK for t in self.trials)


def best_trial(trials: Sequence[Trial]) -> Trial | None:
    """The trial with the least objective (the lowest number on a tie), None if none succeeded."""
    ok = [t for t in trials if t.status == OK and t.objective is not None]
    return min(ok, key=lambda t: (t.objective, t.number)) if ok else None


# --- the executor, kept across batches ------------------------------------------------------


class _Feed:
    """The executor's work: batches of tasks appended as the study asks for them.

    :func:`trapctl.sweep.executors.execute` pulls from its iterator only when a worker is free,
    after it hands back a result; an iterator that is empty for now (rather than a generator
    that has ended) lets one pool of workers serve every batch of the study. If an executor
    ever stops at the empty feed anyway, :class:`_Runner` starts another.
    """

    def __init__(self) -> None:
        self._queue: list[list[Task]] = []

    def __iter__(self) -> Iterator[list[Task]]:
        return self

    def __next__(self) -> list[Task]:
        if not self._queue:
            raise StopIteration
        return self._queue.pop(0)

    def push(self, work: list[list[Task]]) -> None:
        self._queue.extend(work)

    def __len__(self) -> int:
        return len(self._queue)


class _Runner:
    """Runs lists of tasks on the sweep's executor and returns when each list is done."""

    def __init__(self, executor: str, workers: int, address: str | None, connect_timeout: float) -> None:
        self.executor = executor
        self.workers = workers
        self.address = address
        self.connect_timeout = connect_timeout
        self.feed = _Feed()
        self.stream: Any = None
        self.runs = 0

    def run(self, tasks: list[Task], on_result: Callable[[dict[str, Any]], None]) -> None:
        if not tasks:
            return
        waiting = {tid for tid, _ in tasks}
        self.feed.push(list(batches(tasks, batch_size(len(tasks), self.workers))))
        while waiting:
            if self.stream is None:
                self.stream = execute(
                    self.feed,
                    executor=self.executor,
                    workers=self.workers,
                    address=self.address,
                    connect_timeout=self.connect_timeout,
                )
            try:
                results = next(self.stream)
            except StopIteration:
                self.stream = None
                if not len(self.feed):
                    raise RunError(f"the executor ended with {len(waiting)} runs not done") from None
                continue
            except BaseException:
                self.stream = None  # the executor stopped its workers on the way out
                raise
            for result in results:
                waiting.discard(result["run_id"])
                self.runs += 1
                on_result(result)

    def close(self) -> None:
        if self.stream is not None:
            self.stream.close()
            self.stream = None


# --- the driver -----------------------------------------------------------------------------


@dataclass
class _State:
    """What the driver has so far (read on an interruption)."""

    trials: dict[int, Trial] = field(default_factory=dict)
    optima: dict[str, Any] | None = None


def _spec_texts(study: Study, specs: Sequence[Experiment], block: Mapping[str, Any], label: str) -> list[str]:
    """The canonical JSON of each spec with ``block`` (a SpecError names ``label``)."""
    from trapctl.sweep.expand import canonical_json

    return [canonical_json(_with_block(e, block, label).model_dump(mode="json")) for e in specs]


def _gap(ise: float | None, optimum: Mapping[str, Any] | None) -> float | None:
    from trapctl.optimum import gaps

    best = (optimum or {}).get("ise")
    return gaps(ise, best, None)[0] if isinstance(best, (int, float)) else None


def _mean(values: Sequence[float]) -> float:
    return math.fsum(values) / len(values)


def _finished(
    study: Study, number: int, params: dict[str, Any], results: dict[int, dict[str, Any]], optima: Any
) -> Trial:
    """A trial from its runs (spec index → run result)."""
    names = study.names
    ise: dict[str, float | None] = {}
    errors: list[str] = []
    for i, name in enumerate(names):
        r = results[i]
        if r["status"] == "ok":
            ise[name] = float(r["summary"]["ise"])
        else:
            ise[name] = None
            errors.append(f"{name}: {r.get('error')}")
    gap = {n: _gap(ise[n], optima.get(n)) for n in names} if study.objective == "gap" else {}
    if errors:
        return Trial(number, params, FAIL, ise, gap, None, errors[0])
    values = list(gap.values()) if study.objective == "gap" else list(ise.values())
    if any(v is None for v in values):
        return Trial(number, params, FAIL, ise, gap, None, "no gap: a spec's optimum is 0")
    return Trial(number, params, OK, ise, gap, _mean([v for v in values if v is not None]), None)


def _sampler(study: Study) -> Any:
    optuna = require_optuna()
    if study.sampler == "cmaes":
        import importlib.util

        if importlib.util.find_spec("cmaes") is None:  # Optuna's CMA-ES imports it when it first samples
            raise SpecError("--sampler cmaes needs the cmaes package: pip install 'trapctl[tune]'")
        return optuna.samplers.CmaEsSampler(seed=study.seed, warn_independent_sampling=False)
    # Explicit, not Optuna's defaults (which changed between versions): the multivariate TPE,
    # running trials of a batch as "liars" so that one batch spreads out, and the first batch
    # as its random start-up.
    return optuna.samplers.TPESampler(
        seed=study.seed, n_startup_trials=study.batch, multivariate=True, constant_liar=True
    )


@contextmanager
def _quiet(optuna: Any) -> Iterator[None]:
    """Optuna's log lines (a study created, each trial told) off: the study reports through
    ``progress``; its warnings stay."""
    before = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(before)


def _solve_optima(study: Study, runner: _Runner, progress: Progress | None) -> dict[str, Any]:
    """Each spec's whole-run optimum, solved on the executor (``--objective gap``)."""
    from trapctl.optimum import require_casadi
    from trapctl.sweep.bound import PREFIX
    from trapctl.sweep.expand import canonical_json

    require_casadi()
    specs = list(study.train) + list(study.holdout)
    tasks = [(f"{PREFIX}{i}", canonical_json(e.model_dump(mode="json"))) for i, e in enumerate(specs)]
    records: dict[str, Any] = {}

    def got(result: dict[str, Any]) -> None:
        e = specs[int(result["run_id"][len(PREFIX) :])]
        if result["status"] != "ok":
            raise RunError(f"--objective gap: the whole-run optimum of {e.name} failed: {result.get('error')}")
        records[e.name] = result["optimum"]
        if progress is not None:
            progress("optima", len(records), len(specs), None)

    if progress is not None:
        progress("optima", 0, len(specs), None)
    runner.run(tasks, got)
    return {e.name: records[e.name] for e in specs}


def _trials(
    study: Study,
    runner: _Runner,
    state: _State,
    recorded: Mapping[int, Trial],
    progress: Progress | None,
    on_batch: Callable[[], None],
) -> None:
    """Every batch of the study, asked, run (or replayed) and told in trial order."""
    import warnings

    optuna = require_optuna()
    from optuna.trial import TrialState

    dists = distributions(study.space)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = _sampler(study)
        with _quiet(optuna):
            ostudy = optuna.create_study(direction="minimize", sampler=sampler)
    if study.default_in_space():
        ostudy.enqueue_trial(study.default_params())

    def report() -> None:
        if progress is not None:
            done = [t.objective for t in state.trials.values() if t.objective is not None]
            progress("trials", len(state.trials), study.trials, min(done) if done else None)

    report()
    start = 0
    while start < study.trials:
        size = min(study.batch, study.trials - start)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            asked = [ostudy.ask(dists) for _ in range(size)]
        tasks = _batch_tasks(study, asked, state, recorded, optuna.__version__)
        runner.run(tasks, _collector(study, asked, state, report))
        with _quiet(optuna):
            for t in asked:  # in trial order: what the sampler sees is the same for any executor
                rec = state.trials[t.number]
                if rec.status == OK:
                    ostudy.tell(t, rec.objective)
                else:
                    ostudy.tell(t, state=TrialState.FAIL)
        on_batch()
        start += size


def _batch_tasks(
    study: Study, asked: Sequence[Any], state: _State, recorded: Mapping[int, Trial], version: str
) -> list[Task]:
    """The runs of a batch of asked trials; a recorded trial (``--resume``) and one whose
    parameters make an invalid block are finished at once, without a run."""
    tasks: list[Task] = []
    for t in asked:
        params = {d.path: t.params[d.path] for d in study.space}
        if t.number in recorded:
            rec = recorded[t.number]
            if rec.params != params:
                raise SpecError(
                    f"trial {t.number}: Optuna {version} asks {params}, but the study recorded {rec.params}: "
                    f"it cannot be continued the same way (another Optuna version, or an edited {TRIALS_FILE})"
                )
            state.trials[t.number] = rec
            continue
        try:
            texts = _spec_texts(study, study.train, study.block(params), f"trial {t.number}")
        except SpecError as exc:  # the parameters make an invalid block (e.g. k_min > k_max)
            state.trials[t.number] = Trial(t.number, params, FAIL, error=one_line(exc))
            continue
        tasks += [(f"trial-{t.number}-{i}", text) for i, text in enumerate(texts)]
    return tasks


def _collector(
    study: Study, asked: Sequence[Any], state: _State, report: Callable[[], None]
) -> Callable[[dict[str, Any]], None]:
    """What records each run of a batch; a trial is finished once all its runs are in."""
    params_of = {t.number: {d.path: t.params[d.path] for d in study.space} for t in asked}
    results: dict[int, dict[int, dict[str, Any]]] = {}

    def got(result: dict[str, Any]) -> None:
        _, number_text, index_text = result["run_id"].split("-")
        number, index = int(number_text), int(index_text)
        mine = results.setdefault(number, {})
        mine[index] = result
        if len(mine) == len(study.train):
            state.trials[number] = _finished(study, number, params_of[number], mine, state.optima or {})
            report()

    return got


def _evaluate(
    study: Study, runner: _Runner, trials: Mapping[int, Trial], best: Trial, progress: Progress | None
) -> list[dict[str, Any]]:
    """Default vs tuned on every spec: the training figures from the trials where they hold
    them (trial 0 holds the defaults), the rest run now."""
    default_trial = trials.get(0) if study.default_in_space() else None
    blocks = {"default": study.base, "tuned": study.block(best.params)}
    specs = [("train", e) for e in study.train] + [("holdout", e) for e in study.holdout]
    same = blocks["tuned"] == blocks["default"]  # the defaults won: one run per held-out spec
    rows: list[dict[str, Any]] = []
    tasks: list[Task] = []
    for index, (role, e) in enumerate(specs):
        row: dict[str, Any] = {"name": e.name, "role": role, "default": None, "tuned": None}
        todo = ["default"] if same else ["default", "tuned"]
        if role == "train":
            row["tuned"] = best.ise[e.name]
            todo = [w for w in todo if w != "tuned"]
            if default_trial is not None:  # even where trial 0 failed: that is the default's figure
                row["default"] = default_trial.ise.get(e.name)
                todo.remove("default")
        for which in todo:
            (text,) = _spec_texts(study, [e], blocks[which], f"the {which} controller")
            tasks.append((f"eval-{which}-{index}", text))
        rows.append(row)
    errors: dict[tuple[str, int], str] = {}
    done = [0]

    def got(result: dict[str, Any]) -> None:
        _, which, index_text = result["run_id"].split("-")
        index = int(index_text)
        if result["status"] == "ok":
            rows[index][which] = float(result["summary"]["ise"])
        else:
            errors[(which, index)] = str(result.get("error"))
        done[0] += 1
        if progress is not None:
            progress("evaluation", done[0], len(tasks), None)

    runner.run(tasks, got)
    for (which, index), error in errors.items():
        rows[index][f"{which}_error"] = error
    if same:
        for row in rows:
            row["tuned"] = row["default"]
    return rows


def _gap_rows(rows: list[dict[str, Any]], optima: Mapping[str, Any] | None) -> None:
    for row in rows:
        if optima is not None:
            opt = optima.get(row["name"])
            row["optimum"] = (opt or {}).get("ise")
            row["default_gap"] = _gap(row["default"], opt)
            row["tuned_gap"] = _gap(row["tuned"], opt)


def _write(path: Path, text: str) -> None:
    atomic_write(path, text.encode("utf-8"))


def _results(study: Study, trials: Sequence[Trial], best: Trial | None, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """results.json: what the report says, as numbers."""
    from trapctl.tune.space import space_document

    default = next((t for t in trials if t.number == 0), None) if study.default_in_space() else None
    return {
        "controller": study.variant,
        "label": tuned_label(study.variant),
        "objective": study.objective,
        "sampler": study.sampler,
        "seed": study.seed,
        "trials": study.trials,
        "batch": study.batch,
        "failed": sum(t.status != OK for t in trials),
        "space": space_document(study.space),
        "train": study.names,
        "holdout": [e.name for e in study.holdout],
        "default": {
            "params": study.default_params(),
            "in_space": study.default_in_space(),
            "trial": None if default is None else 0,
            "objective": None if default is None else default.objective,
        },
        "best": None
        if best is None
        else {
            "trial": best.number,
            "objective": best.objective,
            "params": best.params,
            "block": study.block(best.params),
        },
        "specs": rows,
    }


def run_tune(
    study: Study,
    out: str | Path | None = None,
    *,
    root: str | Path = DEFAULT_ROOT,
    force: bool = False,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
    progress: Progress | None = None,
    recorded: Mapping[int, Trial] | None = None,
    optima: Mapping[str, Any] | None = None,
) -> TuneResult:
    """Run ``study`` and place its tune folder at ``out`` (default ``<root>/<UTC stamp>-<variant>``).

    ``workers`` (default: the usable cores) is capped by
    :func:`~trapctl.sweep.executors.cap_workers` unless the runs go to a Ray cluster at
    ``address``. ``force`` replaces an existing ``out`` that is a tune folder. ``recorded``
    (trial number → trial) and ``optima`` are what :func:`resume_tune` takes from a folder.

    Raises
    ------
    SpecError
        A recorded trial that the replay does not ask again (see the module's docstring).
    RunError
        ``objective="gap"`` and an optimum cannot be solved; an executor that failed.
    OutputError
        The folder cannot be written, or ``out`` exists (without ``force``).
    """
    from datetime import UTC, datetime

    from trapctl.sweep.executors import EXECUTORS, ray_session

    if executor not in EXECUTORS:
        raise SpecError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if study.objective == "gap" and optima is None:
        from trapctl.optimum import require_casadi

        require_casadi()
    t0 = time.perf_counter()
    runs_per_batch = min(study.batch, study.trials) * len(study.train)
    n_workers = (
        (workers or usable_cores()) if executor == "ray" and address else cap_workers(workers, runs_per_batch)[0]
    )
    if out is None:
        stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
        final, numbered = Path(root) / f"{stamp}-{study.variant}", True
    else:
        final, numbered = Path(out), False
    recorded = dict(recorded or {})
    state = _State(optima=dict(optima) if optima is not None else None)
    runner = _Runner(executor, n_workers, address, connect_timeout)
    interrupt: KeyboardInterrupt | None = None
    best: Trial | None = None
    rows: list[dict[str, Any]] = []
    complete = False
    # Join (or start) Ray first: an unreachable cluster leaves nothing on disk.
    with ray_session(address, n_workers, connect_timeout) if executor == "ray" else nullcontext():
        with placed_folder(
            final, kind=TUNE_FOLDER, temp_name=f"tune-{study.variant}", numbered=numbered, force=force
        ) as folder:
            tmp = folder.tmp
            import yaml

            _write(tmp / STUDY_FILE, yaml.safe_dump(study.document(), sort_keys=False, allow_unicode=True, width=120))

            def save_trials() -> None:
                _write(tmp / TRIALS_FILE, _trials_csv(study, state.trials.values()))

            try:
                try:
                    if study.objective == "gap" and state.optima is None:
                        state.optima = _solve_optima(study, runner, progress)
                    if state.optima is not None:
                        _write(tmp / OPTIMA_FILE, dumps_json(state.optima))
                    _trials(study, runner, state, recorded, progress, save_trials)
                    best = best_trial(list(state.trials.values()))
                    if best is not None:
                        rows = _evaluate(study, runner, state.trials, best, progress)
                        _gap_rows(rows, state.optima)
                finally:
                    runner.close()
                save_trials()
                trials = [state.trials[n] for n in sorted(state.trials)]
                _finish_folder(tmp, study, trials, best, rows)
                complete = True
            except KeyboardInterrupt as exc:
                if not state.trials:
                    raise  # nothing finished: nothing to keep
                interrupt = exc
                _drop_end(tmp)
                save_trials()
                trials = [state.trials[n] for n in sorted(state.trials)]
            timing = {"wall_s": time.perf_counter() - t0, "executor": executor, "workers": n_workers}
            _write(tmp / TIMING_FILE, dumps_json({**timing, "runs": runner.runs, "complete": complete}))
    assert folder.path is not None
    return TuneResult(
        path=folder.path,
        study=study,
        trials=trials,
        best=best if complete else None,
        rows=rows,
        complete=complete,
        interrupt=interrupt,
        resumed=len(recorded),
        runs=runner.runs,
        wall_s=time.perf_counter() - t0,
        workers=n_workers,
    )


def _trials_csv(study: Study, trials: Any) -> str:
    return trials_text(list(trials), study.space, study.names, study.objective == "gap")


def _finish_folder(
    tmp: Path, study: Study, trials: list[Trial], best: Trial | None, rows: list[dict[str, Any]]
) -> None:
    """best.yaml, specs/, results.json, report.md and the history figure."""
    from trapctl.spec import spec_yaml
    from trapctl.tune.report import SAMPLER_NAMES, plot_history, report_text

    results = _results(study, trials, best, rows)
    if best is not None:
        block = study.block(best.params)
        names = ", ".join(study.names)
        comment = (
            f"{study.variant} tuned by trapctl tune: the best of {study.trials} trials (trial {best.number}), least mean "
            f"{'gap to the optimum' if study.objective == 'gap' else 'ISE'} over {names}"
        )
        _write(tmp / BEST_FILE, best_text(block, comment))
        specs = tmp / SPECS_DIR
        try:
            specs.mkdir()
        except OSError as exc:
            raise OutputError(f"{specs}: cannot create ({exc.strerror or exc})") from None
        for e in list(study.train) + list(study.holdout):
            _write(specs / f"{e.name}.yaml", spec_yaml(_with_block(e, block, "the tuned controller")))
    _write(tmp / RESULTS_FILE, dumps_json(results))
    title = f"{study.variant} on {', '.join(study.names)}: {SAMPLER_NAMES[study.sampler]}, batches of {study.batch}"
    plot_history(trials, study.objective, tmp / HISTORY_FILE, title=title, batch=study.batch)
    _write(tmp / REPORT_FILE, report_text(results, HISTORY_FILE))


def _drop_end(tmp: Path) -> None:
    """Remove what an interrupted end of a study wrote: the folder then holds trials only."""
    import shutil

    for name in (BEST_FILE, RESULTS_FILE, REPORT_FILE, HISTORY_FILE):
        (tmp / name).unlink(missing_ok=True)
    shutil.rmtree(tmp / SPECS_DIR, ignore_errors=True)


def resume_tune(folder: str | Path, **kwargs: Any) -> TuneResult:
    """Continue the study of a tune folder (interrupted or not) to the result it would have
    had uninterrupted, and place it over the folder. ``kwargs``: :func:`run_tune`'s executor
    options and ``progress``."""
    from trapctl.folders import json_object

    folder = Path(folder)
    study = study_from_document(read_study_document(folder), str(folder / STUDY_FILE))
    recorded = read_trials(folder / TRIALS_FILE, study.space, study.names, study.objective == "gap", study.trials)
    optima = None
    if study.objective == "gap" and recorded:
        optima = json_object(folder / OPTIMA_FILE)
        if optima is None or set(optima) != {e.name for e in (*study.train, *study.holdout)}:
            raise SpecError(f"{folder / OPTIMA_FILE}: missing or not the optima of this study")
    return run_tune(study, folder, force=True, recorded=recorded, optima=optima, **kwargs)
