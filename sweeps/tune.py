"""Optuna tuning of CCFDM's curiosity weight C and its decay gamma: `python -m sweeps.tune` (`make tune`).

    python -m sweeps.tune --task cartpole_swingup --trials 20 --budget 100k --seeds 1,2
    python -m sweeps.tune --smoke --trials 2                      # about 25 s on 2 CPU cores
    python -m sweeps.tune --storage postgresql://user:pw@host/db --workers 4   # shared study
    python -m sweeps.tune --storage postgresql://user:pw@host/db --worker-id 1  # the same study, another machine

Search space: C = agent.intrinsic_weight and gamma = agent.intrinsic_decay, both log-uniform
(defaults 0.01-1 and 1e-6-1e-4). Objective (maximised): the mean evaluation return at the budget,
averaged over the seeds (--objective final; Table 1's metric), or the normalised area under the
evaluation curve (--objective auc: mean return over the eval grid, trapezoid rule).

Each trial runs its seeds one after another under <study_dir>/trials/<trial>/seed<k>, with the
normal harness (records, checkpoints, exact resume). Every evaluation is reported to the trial
(step = seed index x (budget + 1) + env step, so trials compare like with like), and the pruner
(median by default, or hyperband) stops hopeless trials: their run's meta.json says "pruned".

--trials N is the study's total: a call runs trials until the study holds N finished trials
(complete, pruned, or failed with a non-finite loss), counting trials other workers are running.
Re-running the same command continues the study; a trial that was interrupted (Ctrl-C, a killed
worker) is run again with the same parameters in the same run dirs, so it resumes from its last
checkpoint. The summary (best.json, trials.csv, history/importance/intermediate PNGs) is written
to the study dir at the end of every call (--summary-only just writes it).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import subprocess
import sys
import time
import warnings
import zlib
from pathlib import Path

from ccfdm.harness import validation
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.benchmark import budget_label
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.loop import RunFailed, RunPruned, run
from ccfdm.harness.run_record import RunRecord, eval_returns
from sweeps.compose import compose_run
from sweeps.locks import flock, lock_held, run_lock
from sweeps.selection import parse_budget, parse_list, parse_seeds

# The search space: name -> (config key, default low, default high); both log-uniform.
PARAMS = {
    "C": ("agent.intrinsic_weight", 0.01, 1.0),
    "gamma": ("agent.intrinsic_decay", 1e-6, 1e-4),
}
# What --smoke adds: a real but tiny run (the tiny profile, smaller nets; not a meaningful score).
SMOKE_OVERRIDES = ["profile=tiny"]
SMOKE_BUDGET = 1000
# Trials that count towards --trials: complete, pruned, and failed with a non-finite loss (a result
# about those parameters). Interrupted trials are retried instead; other errors stop the call.
COUNTED = ("COMPLETE", "PRUNED")


class TrialPrunedRun(RunPruned):
    """Raised from the training loop's on_eval; run() marks the run "pruned" and re-raises."""


GAMMA_WARN = 1e-2  # above this upper end of gamma, say what it means
RANGE_FLAGS = ("--c-range", "--gamma-range")


def join_range_values(argv: list[str]) -> list[str]:
    """`--gamma-range -1,1` as `--gamma-range=-1,1`: argparse takes a value starting with '-' for a flag."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in RANGE_FLAGS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def parse_args(argv=None):
    summary, details = __doc__.split("\n\n", 1)
    p = argparse.ArgumentParser(prog="python -m sweeps.tune", description=summary, epilog=details,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="cartpole_swingup")
    p.add_argument("--agent", default="ccfdm")
    p.add_argument("--trials", type=int, default=20, help="total finished trials the study should hold (default 20)")
    p.add_argument("--budget", default=None, help="env steps per run (default 100k; --smoke: 1000)")
    p.add_argument("--seeds", default="1", help="seeds averaged per trial, e.g. 1,2,3 or 1-3 (default 1)")
    p.add_argument("--objective", choices=["final", "auc"], default="final")
    p.add_argument("--c-range", default=None, help=f"LOW,HIGH for C (default {PARAMS['C'][1]},{PARAMS['C'][2]})")
    p.add_argument("--gamma-range", default=None,
                   help=f"LOW,HIGH for gamma (default {PARAMS['gamma'][1]},{PARAMS['gamma'][2]})")
    p.add_argument("--pruner", default="median", help="median | hyperband | none | threshold:<lower>")
    p.add_argument("--study-name", default=None, help="default: <agent>-<task>-<budget>")
    p.add_argument("--study-dir", default=None, help="storage, trial runs and summary (default results/optuna/<study>)")
    p.add_argument("--storage", default=None,
                   help="an RDB URL (postgresql://..., sqlite:///...) or a journal file path; default "
                        "<study_dir>/journal.log (no server)")
    p.add_argument("--heartbeat", type=float, default=60.0,
                   help="RDB storage: seconds between a running trial's heartbeats (default 60)")
    p.add_argument("--grace-period", type=float, default=300.0,
                   help="RDB storage: a trial without a heartbeat for this long is failed and retried (default 300)")
    p.add_argument("--sampler-seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes on this machine")
    p.add_argument("--worker-id", type=int, default=0, help="this worker's index (its sampler seed derives from it)")
    p.add_argument("--no-setup", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--create-only", action="store_true", help="create (or check) the study and stop")
    p.add_argument("--summary-only", action="store_true", help="write the summary and stop")
    p.add_argument("--board", action="store_true",
                   help="serve optuna-dashboard over the study of --study-dir on 127.0.0.1 (make tune-board)")
    p.add_argument("--port", type=int, default=8080, help="--board: the dashboard's port (default 8080)")
    p.add_argument("--smoke", action="store_true", help=f"tiny runs ({SMOKE_BUDGET} env steps, small nets)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="extra ccfdm.train override")
    return p.parse_args(join_range_values(list(sys.argv[1:] if argv is None else argv)))


# Optuna (and SQLAlchemy under it) load only where a study is opened, so --help and bad input answer at once.


def parse_range(text: str | None, name: str) -> tuple[float, float]:
    field = f"{name.lower()}_range"
    if text is None:
        return PARAMS[name][1], PARAMS[name][2]
    parts = parse_list(text, field) or []
    try:
        low, high = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"{field}: expected LOW,HIGH (two numbers), got {text!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"{field}: bounds must be finite, got {text!r}")
    if low <= 0:
        raise ValueError(f"{field}: low must be > 0 for a log-scale search, got {low}")
    if low >= high:
        raise ValueError(f"{field}: low {low} >= high {high}")
    return low, high


def make_pruner(text: str, budget: int, n_seeds: int):
    import optuna

    if text == "median":
        # Five trials before pruning starts; no pruning in the first quarter of the first seed's run.
        return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=budget // 4)
    if text == "hyperband":
        return optuna.pruners.HyperbandPruner(min_resource=max(1, budget // 10), max_resource=n_seeds * (budget + 1),
                                              reduction_factor=3)
    if text == "none":
        return optuna.pruners.NopPruner()
    if text.startswith("threshold:"):
        try:
            lower = float(text.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"pruner: threshold needs a number, got {text!r}") from None
        return optuna.pruners.ThresholdPruner(lower=lower)
    raise ValueError(f"pruner: must be median, hyperband, none or threshold:<lower>, got {text!r}")


def rdb_url(spec: str) -> str:
    """SQLAlchemy's URL for an RDB storage: plain postgresql:// means the psycopg (3) driver, the project's
    `postgres` extra, unless psycopg2 is what is installed; explicit drivers (postgresql+psycopg2://) are kept."""
    scheme, sep, rest = spec.partition("://")
    if scheme in ("postgresql", "postgres"):
        if importlib.util.find_spec("psycopg") is not None:
            return f"postgresql+psycopg{sep}{rest}"
        if importlib.util.find_spec("psycopg2") is None:
            raise ValueError("storage: a PostgreSQL study needs the psycopg driver: pip install '.[postgres]'")
        return f"postgresql+psycopg2{sep}{rest}"
    return spec


def shown_storage(spec: str | None) -> str:
    """The storage as printed and recorded: an RDB URL without its password."""
    if not spec:
        return "journal.log"
    if "://" not in spec:
        return spec
    from sqlalchemy.engine import make_url

    try:
        return make_url(spec).render_as_string(hide_password=True)
    except Exception:
        return spec.split("://", 1)[0] + "://..."


# SQLSTATEs of the ProgrammingError a concurrent CREATE can end with once the winner has committed:
# duplicate_table, duplicate_object (PostgreSQL's errcodes appendix). A unique_violation (on the catalog's
# type names, or a row) is an IntegrityError, a lost race whatever its code.
DUPLICATE_SQLSTATES = {"42P07", "42710"}


def lost_schema_race(err) -> bool:
    """Whether an RDB error is another worker's table creation winning over this one's (not a real fault)."""
    import sqlalchemy.exc

    if isinstance(err, sqlalchemy.exc.IntegrityError):
        return True
    orig = getattr(err, "orig", None)
    return (getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)) in DUPLICATE_SQLSTATES


def open_storage(spec: str | None, study_dir: Path, heartbeat: float = 60.0, grace_period: float = 300.0):
    """The Optuna storage; any problem is a ValueError naming `storage` (before any run)."""
    import optuna
    import sqlalchemy.exc
    from optuna.storages import JournalStorage, RDBStorage
    from optuna.storages.journal import JournalFileBackend

    try:
        if spec and "://" in spec:
            # Heartbeats: a trial whose worker died (on any machine) is failed after the grace period and
            # retried by a live worker (same parameters, same run dirs: it resumes from its checkpoint).
            url = rdb_url(spec)
            for attempt in range(5):
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                        # pool_pre_ping: a connection the server dropped (a restart) is replaced before use
                        storage = RDBStorage(url, heartbeat_interval=heartbeat, grace_period=grace_period,
                                             heartbeat_stale_trial_callback=_retry_callback()(max_retry=3),
                                             engine_kwargs={"pool_pre_ping": True})
                    ride_out_restarts(storage.engine, grace_period)
                    ride_out_dropped_calls(storage, grace_period)
                    storage.get_all_studies()  # connects now
                    return storage
                except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError) as err:
                    # Workers started together on an empty database race to create Optuna's tables (and
                    # alembic's); the loser sees a duplicate and finds the tables made on its next try.
                    if attempt == 4 or not lost_schema_race(err):
                        raise
                    time.sleep(0.5 + attempt)
        path = Path(spec) if spec else study_dir / "journal.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    except ValueError:
        raise
    except Exception as err:
        raise ValueError(f"storage: cannot open {shown_storage(spec) if spec else str(study_dir / 'journal.log')!r}: "
                         f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}") from None


class Tuner:
    def __init__(self, args):
        self.args = args
        self.budget = parse_budget(args.budget) if args.budget else (SMOKE_BUDGET if args.smoke else 100_000)
        self.seeds = parse_seeds(args.seeds) or [1]
        if args.trials < 1:
            raise ValueError(f"trials: must be >= 1, got {args.trials}")
        if args.workers < 1:
            raise ValueError(f"workers: must be >= 1, got {args.workers}")
        self.check_agent(args.agent)
        self._start, self._trained = None, {}  # progress(): this worker's speed
        self.ranges = {"C": parse_range(args.c_range, "C"), "gamma": parse_range(args.gamma_range, "gamma")}
        if self.ranges["gamma"][1] > GAMMA_WARN:
            print(f"[tune] note: gamma up to {self.ranges['gamma'][1]:g} per env step: e^(-gamma t) is "
                  f"{math.exp(-self.ranges['gamma'][1] * 500):.1e} after 500 env steps, so curiosity is off almost "
                  "from the start in that part of the range", file=sys.stderr, flush=True)
        self.pruner_text = args.pruner
        make_pruner(args.pruner, self.budget, len(self.seeds))  # checks the text
        own = {o.split("=", 1)[0] for o in args.set}  # --set wins over --smoke's value of the same key
        smoke = [o for o in (SMOKE_OVERRIDES if args.smoke else []) if o.split("=", 1)[0] not in own]
        self.extra = smoke + list(args.set)
        self.study_name = args.study_name or f"{args.agent}-{args.task}-{budget_label(self.budget)}" + (
            "-smoke" if args.smoke else "")
        self.study_dir = Path(args.study_dir or Path("results/optuna") / self.study_name)
        self.base = [f"agent={args.agent}", f"task={args.task}", f"env_steps={self.budget}",
                     "train.progress=false", *self.extra]
        self.check_config()
        if not 0 < args.heartbeat < args.grace_period:
            raise ValueError(f"heartbeat: must be > 0 and below --grace-period ({args.grace_period:g}), "
                             f"got {args.heartbeat:g}")
        self.storage = open_storage(args.storage, self.study_dir, args.heartbeat, args.grace_period)

    # -- configs ---------------------------------------------------------------------------------
    def run_overrides(self, params: dict, seed: int, run_dir: Path, trial_root: int) -> list[str]:
        return self.base + [f"{PARAMS[k][0]}={params[k]!r}" for k in PARAMS] + [
            f"seed={seed}", f"run_dir={run_dir}", f"+optuna.study={self.study_name}", f"+optuna.trial={trial_root}"]

    @staticmethod
    def check_agent(agent: str) -> None:
        """Only agents with a curiosity weight C and decay gamma (the CCFDM presets) can be tuned."""
        if agent not in agent_names():
            raise ValueError(f"--agent: unknown agent {agent!r}; valid agents: {', '.join(agent_names())}")
        tunable = [a for a in agent_names()
                   if all(PARAMS[k][0].split(".", 1)[1] in compose([f"agent={a}"]).agent for k in PARAMS)]
        if agent not in tunable:
            raise ValueError(f"--agent: {agent!r} has no curiosity weight C or decay gamma to tune; "
                             f"agents that have them: {', '.join(tunable)}")

    def check_config(self) -> None:
        """Compose and validate a run at both corners of the space: bad input stops here."""
        for corner in (0, 1):
            params = {k: self.ranges[k][corner] for k in PARAMS}
            validation.validate(compose_run(self.run_overrides(params, self.seeds[0], Path("_"), 0)))

    def study_config(self) -> dict:
        return {"agent": self.args.agent, "task": self.args.task, "budget": self.budget, "seeds": self.seeds,
                "objective": self.args.objective, "ranges": {k: list(v) for k, v in self.ranges.items()},
                "overrides": self.extra}

    # -- the study -------------------------------------------------------------------------------
    def create_study(self):
        """Create (or load and check) the study; done once, before any worker starts."""
        import optuna

        self.claim_study_dir()
        study = optuna.create_study(study_name=self.study_name, storage=self.storage, direction="maximize",
                                    load_if_exists=True)
        want = self.study_config()
        have = study.user_attrs.get("tune_config")
        if have is None:
            study.set_user_attr("tune_config", want)
        elif have != want:
            diff = {k: (have.get(k), want[k]) for k in want if have.get(k) != want[k]}
            raise ValueError(f"study: {self.study_name!r} was created with another setting: " +
                             "; ".join(f"{k}: study {a!r}, this call {b!r}" for k, (a, b) in diff.items()) +
                             ". Use another --study-name / STUDY_DIR, or the study's settings.")
        return study

    def claim_study_dir(self) -> None:
        """A study dir holds one study (its trial dirs are numbered by trial): refuse another."""
        marker = self.study_dir / "study.json"
        if marker.exists():
            owner = json.loads(marker.read_text()).get("study")
            if owner != self.study_name:
                raise ValueError(f"study_dir: {self.study_dir} holds study {owner!r}, not {self.study_name!r}; "
                                 f"choose another STUDY_DIR (or pass --study-name {owner})")
        else:
            self.study_dir.mkdir(parents=True, exist_ok=True)
            marker.write_text(json.dumps({"study": self.study_name,
                                          "storage": shown_storage(self.args.storage)}) + "\n")

    def load_study(self, worker_id: int):
        import optuna

        self.claim_study_dir()

        n_before = len(optuna.load_study(study_name=self.study_name, storage=self.storage).trials)
        seed = zlib.crc32(f"{self.args.sampler_seed}/{worker_id}/{n_before}".encode())
        sampler = optuna.samplers.TPESampler(seed=seed)
        study = optuna.load_study(study_name=self.study_name, storage=self.storage, sampler=sampler,
                                  pruner=make_pruner(self.pruner_text, self.budget, len(self.seeds)))
        return study, seed

    def trial_dir(self, root: int) -> Path:
        return self.study_dir / "trials" / f"{root:04d}"

    @staticmethod
    def root_of(trial) -> int:
        RetryFailedTrialCallback = _retry_callback()

        if "retry_of" in trial.user_attrs:
            return int(trial.user_attrs["retry_of"])
        # a live Trial carries no retry history: read it from the study's record of the same trial
        frozen = trial if hasattr(trial, "system_attrs") else trial.study.get_trials(deepcopy=False)[trial.number]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            history = RetryFailedTrialCallback.retry_history(frozen)
        return history[0] if history else trial.number

    def recover(self, study) -> list[int]:
        """Fail RUNNING trials whose worker is dead (their trial lock is free) and queue a retry of
        every interrupted trial; returns the trial roots queued."""
        from optuna.trial import TrialState

        dead = set()
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            lock = self.trial_dir(self.root_of(t)) / ".trial.lock"
            if lock.exists() and not lock_held(lock):
                study.tell(t.number, state=TrialState.FAIL)
                dead.add(t.number)
        latest: dict[int, object] = {}
        for t in study.get_trials(deepcopy=False):
            latest[self.root_of(t)] = t  # trials come in number order: the last one wins
        queued = []
        for root, t in sorted(latest.items()):
            if t.state == TrialState.FAIL and (t.number in dead or t.user_attrs.get("interrupted")):
                study.enqueue_trial(t.params, user_attrs={"retry_of": root}, skip_if_exists=False)
                queued.append(root)
        return queued

    def counts(self, study) -> tuple[int, int]:
        from optuna.trial import TrialState

        done = running = 0
        for t in study.get_trials(deepcopy=False):
            if t.state.name in COUNTED or (t.state == TrialState.FAIL and t.user_attrs.get("run_failed")):
                done += 1
            elif t.state == TrialState.RUNNING:
                running += 1
        return done, running

    # -- one trial -------------------------------------------------------------------------------
    def objective(self, trial) -> float:
        import optuna

        params = {k: trial.suggest_float(k, *self.ranges[k], log=True) for k in PARAMS}
        root = self.root_of(trial)
        tdir = self.trial_dir(root)
        tdir.mkdir(parents=True, exist_ok=True)
        trial.set_user_attr("run_dir", str(tdir))
        reported: set[int] = set()

        def report(step: int, value: float) -> None:
            if step not in reported:
                reported.add(step)
                trial.report(value, step)

        scores = []
        with flock(tdir / ".trial.lock") as got:
            if not got:
                raise RuntimeError(f"trial dir {tdir} is in use by another worker")
            try:
                for i, seed in enumerate(self.seeds):
                    run_dir = tdir / f"seed{seed}"
                    offset = i * (self.budget + 1)
                    for step, value in sorted(eval_returns(run_dir).items()):  # an earlier attempt's evals
                        report(offset + step, value)
                    if trial.should_prune():
                        RunRecord(run_dir).prune_unfinished()
                        raise optuna.TrialPruned(f"pruned at seed {seed} (from its earlier evaluations)")

                    def on_eval(env_step: int, mean_return: float, offset=offset, seed=seed) -> None:
                        report(offset + env_step, mean_return)
                        pruned = trial.should_prune()
                        self.progress(trial.number, seed, env_step, mean_return, pruned, offset)
                        if pruned:
                            raise TrialPrunedRun(f"pruned by {type(trial.study.pruner).__name__} at seed {seed}, "
                                                 f"env step {env_step} (return {mean_return:.1f})")

                    cfg = compose_run(self.run_overrides(params, seed, run_dir, root))
                    with run_lock(run_dir) as free:
                        if not free:
                            raise RuntimeError(f"{run_dir} is in use by another process")
                        run(cfg, on_eval=on_eval)
                    scores.append(self.score(run_dir))
                    trial.set_user_attr(f"score_seed{seed}", scores[-1])
            except TrialPrunedRun as err:
                raise optuna.TrialPruned(str(err)) from None
            except KeyboardInterrupt:
                trial.set_user_attr("interrupted", True)
                raise
            except RunFailed:
                trial.set_user_attr("run_failed", True)  # non-finite loss: a (bad) result, counted
                raise
        return float(sum(scores) / len(scores))

    def progress(self, number: int, seed: int, env_step: int, mean_return: float, pruned: bool, offset: int) -> None:
        """One line per evaluation, with this worker's estimate of the time the study still needs (at its
        speed so far; pruned trials end early, so it errs long)."""
        now = time.time()
        self._start = self._start or now
        self._trained[number] = max(self._trained.get(number, 0), offset + env_step)
        done = sum(self._trained.values())
        planned = self.args.trials * len(self.seeds) * self.budget
        eta = "?"
        if done and now > self._start:
            eta = f"{max(planned - done, 0) / (done / (now - self._start)) / max(self.args.workers, 1) / 60:.0f} min"
        print(f"[tune] trial {number} seed {seed} env step {env_step}: return {mean_return:.1f}"
              f"{' -> pruned' if pruned else ''}; study ETA {eta}", flush=True)

    def score(self, run_dir: Path) -> float:
        rows = eval_returns(run_dir)
        if self.budget not in rows:
            raise RuntimeError(f"{run_dir}/eval.csv has no evaluation at the budget {self.budget}")
        if self.args.objective == "final":
            return rows[self.budget]
        steps = sorted(s for s in rows if s <= self.budget)
        area = sum((b - a) * (rows[a] + rows[b]) / 2 for a, b in zip(steps, steps[1:]))
        return area / (steps[-1] - steps[0]) if len(steps) > 1 else rows[steps[0]]

    # -- the loop --------------------------------------------------------------------------------
    def work(self, worker_id: int) -> int:
        import optuna

        study, seed = self.load_study(worker_id)
        optuna.logging.set_verbosity(optuna.logging.WARNING)  # its per-trial INFO lines repeat ours
        print(f"[tune] worker {worker_id}: study {self.study_name!r}, sampler seed {seed}", flush=True)
        ran = 0
        while True:
            # A trial whose worker stopped sending heartbeats (killed, machine lost) is failed here and
            # queued again, so it is neither counted as running nor left unfinished.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)
            done, running = self.counts(study)
            if done + running >= self.args.trials:
                break
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                ours: list = []  # this worker's trial (the study's last one may be another worker's)
                study.optimize(self.objective, n_trials=1, catch=(RunFailed,),
                               callbacks=[lambda _study, frozen, ours=ours: ours.append(frozen)])
            ran += 1
            for t in ours:
                print(f"[tune] trial {t.number}: {t.state.name} value={t.value} params={t.params}", flush=True)
        return ran


def retrying(call, errors: tuple[type[BaseException], ...], seconds: float, sleep=time.sleep,
             clock=time.monotonic, pause: float = 0.5, on_first_retry=None, retry_if=None):
    """call(), tried again every `pause` s while it raises one of `errors` (for which `retry_if(error)` holds, if
    given), for up to `seconds`; then the error. `on_first_retry(error)` is called once, before the first try
    again."""
    deadline = clock() + seconds
    retried = False
    while True:
        try:
            return call()
        except errors as err:
            if clock() >= deadline or (retry_if is not None and not retry_if(err)):
                raise
            if not retried and on_first_retry is not None:
                on_first_retry(err)
            retried = True
            sleep(pause)


def ride_out_restarts(engine, seconds: float) -> None:
    """New database connections of `engine` wait out a server that refuses them (restarting) for up to `seconds`.

    pool_pre_ping replaces the connections a restart dropped, but a connection asked for while the server is
    down is refused at once; in Optuna's heartbeat thread that ends the thread (a traceback), and its trial
    is then failed as stale after the grace period. So a connect is retried for up to the grace period: a
    heartbeat that cannot get through by then has lost its trial anyway."""
    from sqlalchemy import event

    def say(err):
        print(f"[tune] the database refused a connection ({str(err).splitlines()[0]}); trying again for up to "
              f"{seconds:g} s", file=sys.stderr, flush=True)

    @event.listens_for(engine, "do_connect")
    def connect(dialect, connection_record, cargs, cparams):
        return retrying(lambda: dialect.connect(*cargs, **cparams), (dialect.loaded_dbapi.OperationalError,), seconds,
                        on_first_retry=say)


# The RDBStorage calls a running trial makes that can simply be made again: each reads, or writes the row it
# names (an upsert), so a second try after a first one that did commit changes nothing. Optuna's heartbeat thread
# makes record_heartbeat every interval; a trial's evaluations make the others.
REPEATABLE_STORAGE_CALLS = (
    "record_heartbeat", "set_trial_intermediate_value", "set_trial_user_attr", "set_trial_system_attr",
    "get_trial", "_get_trials", "get_trial_id_from_study_id_trial_number", "_get_best_trial_id",
    "_get_stale_trial_ids", "get_all_studies", "get_study_id_from_name", "get_study_name_from_id",
    "get_study_directions", "get_study_user_attrs", "get_study_system_attrs", "get_trial_user_attrs",
    "get_trial_system_attrs",
)


def dropped_connection(err: BaseException) -> bool:
    """Whether `err` (Optuna wraps SQLAlchemy's errors in StorageInternalError) came from a closed connection."""
    import sqlalchemy.exc

    cause = err if isinstance(err, sqlalchemy.exc.DBAPIError) else err.__cause__
    # connection_invalidated: the dialect judged the connection dead (psycopg: closed or broken), so the pool
    # dropped it; any other database error is not waited out
    return isinstance(cause, sqlalchemy.exc.DBAPIError) and cause.connection_invalidated


def ride_out_dropped_calls(storage, seconds: float) -> None:
    """The repeatable calls of `storage` are made again, for up to `seconds`, when the server drops them mid-call.

    pool_pre_ping checks a connection when it is taken from the pool, so a restart that lands between that check
    and the query (likeliest in the heartbeat thread, which queries every interval) still fails the query; the
    connection is then discarded, and the call made again gets a new one (ride_out_restarts waits for the server)."""

    def repeatable(name, call):
        def say(err):
            print(f"[tune] the database dropped a connection during {name} "
                  f"({str(err.__cause__ or err).splitlines()[0]}); making it again for up to {seconds:g} s",
                  file=sys.stderr, flush=True)

        def call_again_if_dropped(*args, **kwargs):
            return retrying(lambda: call(*args, **kwargs), (Exception,), seconds, on_first_retry=say,
                            retry_if=dropped_connection)

        return call_again_if_dropped

    for name in REPEATABLE_STORAGE_CALLS:
        if hasattr(storage, name):  # the private ones are those of the Optuna releases pyproject.toml allows
            setattr(storage, name, repeatable(name, getattr(storage, name)))


def _retry_callback():
    import optuna.storages as st

    return getattr(st, "RetryHeartbeatStaleTrialCallback", None) or st.RetryFailedTrialCallback




# ---- summary -----------------------------------------------------------------------------------
def write_summary(study, study_dir: Path) -> dict:
    """best.json, trials.csv and the history / importance / intermediate-value plots (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.trial import TrialState

    study_dir.mkdir(parents=True, exist_ok=True)
    df = study.trials_dataframe(attrs=("number", "value", "params", "state", "datetime_start",
                                       "datetime_complete", "duration", "user_attrs"))
    df.to_csv(study_dir / "trials.csv", index=False)
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    states = {}
    for t in study.get_trials(deepcopy=False):
        states[t.state.name] = states.get(t.state.name, 0) + 1
    summary: dict = {"study": study.study_name, "n_trials": len(study.trials), "states": states,
                     "tune_config": study.user_attrs.get("tune_config"), "plots": {}}
    if complete:
        best = study.best_trial
        summary["best"] = {"number": best.number, "value": best.value, "params": best.params,
                           "config_overrides": [f"{PARAMS[k][0]}={v!r}" for k, v in best.params.items() if k in PARAMS],
                           "run_dir": best.user_attrs.get("run_dir")}
    plots = {
        "history.png": optuna.visualization.matplotlib.plot_optimization_history,
        "importance.png": optuna.visualization.matplotlib.plot_param_importances,
        "intermediate.png": optuna.visualization.matplotlib.plot_intermediate_values,
    }
    for name, plot in plots.items():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ax = plot(study)
            fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
            fig.tight_layout()
            fig.savefig(study_dir / name, dpi=120)
            plt.close(fig)
            summary["plots"][name] = "written"
        except Exception as err:
            summary["plots"][name] = f"not drawn: {type(err).__name__}: {err}"
            plt.close("all")
    (study_dir / "best.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


DASHBOARD_INSTALL = "pip install -e '.[dashboard]'"


def board_storage(args):
    """The storage of the study in --study-dir as its study.json records it (--storage wins: a PostgreSQL URL is
    recorded without its password); ValueError naming the field when there is none to open."""
    if not args.study_dir:
        raise ValueError("study_dir: --board serves the study of a study dir: pass --study-dir (STUDY_DIR=...)")
    study_dir = Path(args.study_dir)
    marker = study_dir / "study.json"
    if not marker.is_file():
        raise ValueError(f"study_dir: {study_dir} holds no study (no study.json): run `make tune STUDY_DIR=...` first")
    recorded = json.loads(marker.read_text())
    spec = args.storage or recorded.get("storage")
    if spec == shown_storage(None):
        spec = None  # the study dir's own journal.log
    elif spec and "://" in spec and "***" in spec:
        raise ValueError(f"storage: {spec} is recorded without its password: pass the URL, STORAGE=postgresql://...")
    if spec is None and not (study_dir / "journal.log").is_file():
        raise ValueError(f"storage: {study_dir / 'journal.log'} does not exist")
    return recorded.get("study"), open_storage(spec, study_dir)


def serve_board(args) -> int:
    """optuna-dashboard over the study's own storage, on 127.0.0.1 until Ctrl-C."""
    if importlib.util.find_spec("optuna_dashboard") is None:
        print(f"error: optuna-dashboard is not installed; install the project's dashboard extra: {DASHBOARD_INSTALL}",
              file=sys.stderr)
        return 2
    try:
        name, storage = board_storage(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from optuna_dashboard import run_server

    print(f"[tune] optuna-dashboard of study {name!r} at http://127.0.0.1:{args.port}/dashboard/ (Ctrl-C stops it; "
          f"from another machine: ssh -L {args.port}:localhost:{args.port})", flush=True)
    with contextlib.suppress(KeyboardInterrupt):
        run_server(storage, host="127.0.0.1", port=args.port)
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.board:
        return serve_board(args)
    try:
        tuner = Tuner(args)
        study = tuner.create_study() if not args.no_setup else None
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"[tune] study {tuner.study_name!r} in {tuner.study_dir} (storage: {shown_storage(args.storage)}); "
          f"{args.agent} on {args.task}, {tuner.budget} env steps, seeds {tuner.seeds}, objective {args.objective}, "
          f"C in {tuner.ranges['C']}, gamma in {tuner.ranges['gamma']}, pruner {args.pruner}", flush=True)
    if args.create_only:
        return 0
    rc = 0
    try:
        if not args.summary_only:
            if not args.no_setup:
                report_recovery(tuner, study)
            if args.workers == 1 or args.no_setup:
                tuner.work(args.worker_id)
            else:
                rc = run_local_workers(args, list(argv if argv is not None else sys.argv[1:]))
    except KeyboardInterrupt:
        print("[tune] interrupted; re-run the same command to resume the study", file=sys.stderr)
        rc = 130
    except Exception as err:
        print(f"[tune] error: {type(err).__name__}: {err}", file=sys.stderr)
        rc = 1
    if not args.no_setup:
        import optuna

        summary = write_summary(optuna.load_study(study_name=tuner.study_name, storage=tuner.storage), tuner.study_dir)
        best = summary.get("best")
        print(f"[tune] trials: {summary['states']}")
        if best:
            print(f"[tune] best trial {best['number']}: value {best['value']:.2f}, "
                  f"{' '.join(best['config_overrides'])}")
        else:
            print("[tune] no completed trial yet")
        print(f"[tune] summary: {tuner.study_dir}/best.json, trials.csv, history.png, importance.png, intermediate.png")
    return rc


def report_recovery(tuner: Tuner, study) -> None:
    """Queue again the trials of dead workers on this machine, then say where the study stands."""
    queued = tuner.recover(study)
    if queued:
        print(f"[tune] resuming interrupted trial(s) {queued} (same parameters, same run dirs)", flush=True)
    done, running = tuner.counts(study)
    print(f"[tune] {done} of {tuner.args.trials} trials finished, {running} running elsewhere", flush=True)


def run_local_workers(args, argv: list[str]) -> int:
    """--workers N: N worker processes on this machine (ids worker_id .. worker_id + N - 1); the worst exit code."""
    procs = []
    for i in range(args.workers):
        cmd = [sys.executable, "-m", "sweeps.tune", *_without(argv, "--workers", "--worker-id"),
               "--no-setup", "--worker-id", str(args.worker_id + i)]
        procs.append(subprocess.Popen(cmd))
    return max(p.wait() for p in procs)


def _without(argv: list[str], *flags: str) -> list[str]:
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in flags:
            skip = True
            continue
        if any(a.startswith(f + "=") for f in flags):
            continue
        out.append(a)
    return out


if __name__ == "__main__":
    sys.exit(main())
