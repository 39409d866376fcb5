"""`make gpu-window MINUTES=8 OUT=<dir>`: one short GPU window turned into finished, recorded runs.

    python -m sweeps.operations.gpu_window --minutes 8 --out <dir> [--device auto] [--tiny] [--work <dir>]

1. Preflight (seconds): torch, the GPU and its driver, the GL renderer of a real dm_control render (on a
   GPU a software renderer such as llvmpipe stops the window at once, naming the fix), library versions.
2. Bench: each queued agent's update time at two batch sizes (ccfdm.bench), render frames/s, the speed
   levers of the card (TF32, torch.compile of the conv trunks; channels_last is measured per run by
   ccfdm.harness.compute) kept where they help, and the total env steps/s of 1, 2, 4, 8 and 12 concurrent runs
   (real `ccfdm.train` processes, paused and resumed with SIGSTOP / SIGCONT, so they start only once).
3. Runs from the queue (sweeps/gpu_window.yaml, table order; cells already finished in results/runs are
   skipped) as many at once as the bench found fastest, each a `ccfdm.train` process pinned to its own core
   with one thread. A run starts only if its estimate ends before the deadline (where the next cell in table
   order would not, a later, shorter one may); at the deadline the rest are stopped (status interrupted).
4. The finished runs' records (config.yaml, meta.json, eval.csv, train.csv) with the window's provenance,
   paths relative to the project, packed into at most 7 archives of at most 16 MiB each (`--archives`,
   `--archive-mib`: what the lent machines return), plus window.json:
   <out>/records-<k>.tar.gz. `python -m sweeps.operations.import_records <archive>` lands them in results/runs.

`--tiny` is the same path end to end on a CPU in a few minutes: a few thousand env steps per run at small
batch and frame sizes, device=cpu, the same archive layout (import_records refuses such runs for the table
unless told otherwise: they are not the suite's configs).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ccfdm.harness import compute as compute_lib
from ccfdm.harness.benchmark import EPISODE_ENV_STEPS
from ccfdm.harness.envs import DMCEnv, configure_gl, gl_renderer_string
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.measure import FixedBatchReplay, bench_agent, bench_render, make_agent, random_batch, time_updates
from ccfdm.harness.provenance import PROJECT_ROOT
from ccfdm.harness.run_record import META_NAME, TRAIN_NAME, sealed_meta_text
from ccfdm.harness.runtime import library_versions
from sweeps.compose import compose_run
from sweeps.existing_runs import read_run
from sweeps.grid import expand, load_spec, make_plan
from sweeps.operations.landing import RESULTS_RUNS, portable_records

WINDOW_SPEC = "gpu_window"
CONCURRENCY_LEVELS = (1, 2, 4, 8, 12)
# What comes back from the lent machines: at most 8 files (7 archives plus window.json), each of at most 16 MiB;
# another arrangement passes --archives / --archive-mib.
ARCHIVE_MAX_BYTES = 16 * 2**20
ARCHIVE_MAX_FILES = 7
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "unknown")
# Tiny mode: the queue's first task, two seeds, 1000 env steps per run, the tiny profile (small batches and frames).
TINY = {"tasks": ["cartpole_swingup"], "seeds": [1, 2], "budget": 1000,
        "overrides": ["profile=tiny", "train.eval_at_start=false"]}
# Bench processes: the queue's first cell, but no evaluation or checkpoint while they are measured.
BENCH_RUN_OVERRIDES = ["env_steps=1000000", "train.eval_every_env_steps=1000000", "train.eval_at_start=false",
                       "train.checkpoint_every_env_steps=1000000", "train.warmup_agent_steps=50",
                       "train.log_every_updates=2", "train.replay_capacity=10000"]
SAFETY = 1.15  # estimates are scaled by this until finished runs calibrate them


class WindowError(ValueError):
    """Bad input or a machine that cannot run the window: one line, exit 2, nothing trained."""


# ---- 1. preflight ----------------------------------------------------------------------------------
def nvidia_driver() -> str | None:
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"],
                             capture_output=True, text=True, timeout=20)
        return out.stdout.strip().splitlines()[0] if out.returncode == 0 and out.stdout.strip() else None
    except (OSError, subprocess.SubprocessError):
        return None


def preflight(device_name: str, tiny: bool) -> dict:
    """What the window runs on; raises WindowError when it cannot use the GPU it was asked for."""
    t = time.perf_counter()
    if device_name == "auto":
        device_name = "cpu" if tiny or not torch.cuda.is_available() else "cuda"
    if device_name.startswith("cuda") and not torch.cuda.is_available():
        raise WindowError(f"--device: {device_name} asked for, but torch {torch.__version__} sees no CUDA device "
                          "(--tiny runs the CPU path)")
    if device_name == "cpu" and not tiny:
        raise WindowError("--device: no CUDA device here; a window trains on a GPU (--tiny runs the CPU path)")
    fix = ("unpack the GL loaders first (source device-bundle/setup.sh, or apt-get install libegl1 libglvnd0 "
           "libopengl0 libgl1 libglx0), export MUJOCO_GL=egl, and where the driver lives in /usr/local/nvidia export "
           "__EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json")
    try:
        gl = configure_gl()
        env = DMCEnv("cartpole_swingup", action_repeat=8, seed=0, image_size=84)
        env.reset()
    except Exception as err:
        raise WindowError(f"preflight: dm_control cannot render ({type(err).__name__}: {str(err)[:200]}); "
                          f"{fix}") from None
    renderer = gl_renderer_string(env.physics)
    if device_name.startswith("cuda") and any(s in renderer.lower() for s in SOFTWARE_RENDERERS):
        raise WindowError(f"preflight: dm_control renders with {renderer!r} (MUJOCO_GL={gl}), not the NVIDIA "
                          f"driver: {fix}")
    cuda = device_name.startswith("cuda")
    return {"device": device_name, "gpu": torch.cuda.get_device_name(torch.device(device_name)) if cuda else None,
            "driver": nvidia_driver() if cuda else None, "cuda": torch.version.cuda if cuda else None,
            "gl_backend": gl, "gl_renderer": renderer, "versions": library_versions(),
            "cpu_cores": sorted(os.sched_getaffinity(0)), "seconds": round(time.perf_counter() - t, 1)}


# ---- the queue -------------------------------------------------------------------------------------
def window_queue(work_runs: Path, tiny: bool, results_runs: Path = RESULTS_RUNS):
    """The window's cells in table order (task, then method, then seed), each with the extra overrides it
    carries beyond the suite's cell; cells finished (or covered by a longer run) in results/runs are dropped."""
    spec = load_spec(WINDOW_SPEC)
    tasks = TINY["tasks"] if tiny else [str(t) for t in spec.sweep.tasks]
    methods = [str(m) for m in spec.sweep.methods]
    seeds = TINY["seeds"] if tiny else [int(s) for s in spec.sweep.seeds]
    budget = TINY["budget"] if tiny else int(spec.sweep.budget)
    queued = []
    for method in methods:
        extra = list(TINY["overrides"]) if tiny else []  # the profile sizes frames per agent
        cells = expand(load_spec(WINDOW_SPEC, runs_root=str(work_runs), tasks=tasks, methods=[method], seeds=seeds,
                                 budget=budget, extra_overrides=extra))
        # "covered": a finished run of this task, method and seed in results/runs has an evaluation at the budget
        queued += [(s.cell, extra) for s in make_plan(cells, results_runs).states if s.state not in ("done", "covered")]
    order = {t: i for i, t in enumerate(tasks)}
    return sorted(queued, key=lambda q: (order[q[0].task], methods.index(q[0].method), q[0].seed))


# ---- 2. bench --------------------------------------------------------------------------------------
def bench_updates(agents: list[str], batch_sizes: list[int], device, repeats: int) -> dict:
    return {f"{a}@{b}": bench_agent(a, b, device, repeats)["update_s"] for a in agents for b in batch_sizes}


def try_levers(agent: str, batch_size: int, device, updates_per_run: int, repeats: int) -> dict:
    """TF32 and torch.compile of the conv trunks, each timed against the plain update in this process;
    a lever is kept when it helps (compile: when its saving over a run pays for its compile time)."""
    def timed(tf32: bool, compile_: bool) -> tuple[float, float]:
        compute_lib.set_tf32(tf32)
        ag, obs_shape = make_agent(agent, batch_size, device)
        replay = FixedBatchReplay(random_batch(batch_size, obs_shape, 1, device))
        t = time.perf_counter()
        if compile_:
            compute_lib.compile_trunks(ag)
            ag.update(replay, 0)
            ag.update(replay, 0)
        first = time.perf_counter() - t
        return time_updates(lambda: ag.update(replay, 0), repeats, device), first

    out = {"cuda_graphs": {"on": False, "tried": False, "why": "the update synchronises with the host each step"}}
    plain, _ = timed(False, False)
    tf32, _ = timed(True, False)
    keep_tf32 = tf32 < 0.97 * plain
    out["tf32"] = {"on": keep_tf32, "tried": True, "update_s_off": round(plain, 5), "update_s_on": round(tf32, 5)}
    base = tf32 if keep_tf32 else plain
    try:
        compiled, compile_s = timed(keep_tf32, True)
        saving = (base - compiled) * updates_per_run
        out["compile"] = {"on": compiled < 0.95 * base and saving > 1.2 * compile_s, "tried": True,
                          "update_s_off": round(base, 5), "update_s_on": round(compiled, 5),
                          "compile_s": round(compile_s, 1), "saving_per_run_s": round(saving, 1)}
    except Exception as err:
        out["compile"] = {"on": False, "tried": True, "error": f"{type(err).__name__}: {str(err)[:200]}"}
    compute_lib.set_tf32(keep_tf32)
    return out


def lever_overrides(levers: dict) -> list[str]:
    return [f"compute.{name}={'true' if levers.get(name, {}).get('on') else 'false'}" for name in ("tf32", "compile")]


def child_env(work: Path) -> dict:
    """One thread per process; the conv-compute choices cached in the window's own cache."""
    return dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", CCFDM_CACHE=str(work / "cache"),
                PYTHONUNBUFFERED="1", HYDRA_FULL_ERROR="0")


def start_train(overrides: list[str], core: int, work: Path, log: Path) -> subprocess.Popen:
    with open(log, "ab") as out:
        return subprocess.Popen([sys.executable, "-m", "ccfdm.train", *overrides, "train.progress=false"],
                                cwd=PROJECT_ROOT, env=child_env(work), stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, preexec_fn=lambda: os.sched_setaffinity(0, {core}))


def last_env_step(run_dir: Path) -> int | None:
    path = run_dir / TRAIN_NAME
    try:
        lines = path.read_text().strip().splitlines()
    except OSError:
        return None
    if len(lines) < 2:
        return None
    try:
        return int(float(next(csv.DictReader(io.StringIO(lines[0] + "\n" + lines[-1])))["env_step"]))
    except (KeyError, ValueError, StopIteration):
        return None


def bench_concurrency(overrides: list[str], levels: list[int], cores: list[int], work: Path, seconds: float,
                      startup_limit: float) -> dict:
    """Total env steps/s of N concurrent runs for each N in levels. All max(levels) processes start once and
    train until each has logged; then each level resumes its first N (SIGCONT) for `seconds` and pauses them."""
    n = max(levels)
    bench = work / "bench"
    bench.mkdir(parents=True, exist_ok=True)
    dirs = [bench / f"run{i}" for i in range(n)]
    t0 = time.perf_counter()
    procs = [start_train([*overrides, *BENCH_RUN_OVERRIDES, f"run_dir={d}"], cores[i % len(cores)], work,
                         bench / f"run{i}.log") for i, d in enumerate(dirs)]
    try:
        ready: list[float | None] = [None] * n  # seconds from start to the first logged update
        while not all(r is not None for r in ready):
            for i, (p, d) in enumerate(zip(procs, dirs)):
                if ready[i] is None and last_env_step(d) is not None:
                    ready[i] = time.perf_counter() - t0
                    p.send_signal(signal.SIGSTOP)
                if p.poll() is not None:
                    raise WindowError(f"bench: a training process exited with {p.returncode} before it trained "
                                      f"(log: {bench / f'run{i}.log'})")
            if time.perf_counter() - t0 > startup_limit:
                raise WindowError(f"bench: training processes took over {startup_limit:.0f} s to start "
                                  f"(logs in {bench})")
            time.sleep(0.2)
        result = {"startup_s": round(statistics.median(ready), 1), "all_started_s": round(max(ready), 1),
                  "seconds_per_level": seconds, "levels": {}}
        for level in levels:
            active = list(range(level))
            before = [last_env_step(dirs[i]) for i in active]
            for i in active:
                procs[i].send_signal(signal.SIGCONT)
            t = time.perf_counter()
            time.sleep(seconds)
            after = [last_env_step(dirs[i]) for i in active]
            elapsed = time.perf_counter() - t
            for i in active:
                procs[i].send_signal(signal.SIGSTOP)
            total = sum(a - b for a, b in zip(after, before)) / elapsed
            result["levels"][level] = {"env_steps_per_s": round(total, 1), "per_run": round(total / level, 1)}
        return result
    finally:
        for p in procs:
            p.send_signal(signal.SIGCONT)
            p.kill()
            p.wait()
        shutil.rmtree(bench, ignore_errors=True)


# ---- 3. runs ---------------------------------------------------------------------------------------
@dataclass
class Run:
    cell: object
    extra: list[str]
    core: int
    proc: subprocess.Popen
    started: float
    estimate_s: float


@dataclass
class Estimator:
    """Seconds of a run: startup, then its training agent steps at the measured seconds per agent step of one
    run among `slots` (adjusted per agent by its update time), and its evaluation steps at that cost less the
    update's (at least a quarter of it); scaled by what finished runs took against their estimates."""
    seconds_per_agent_step: float
    startup_s: float
    update_s: dict           # agent -> seconds of one update at its batch size
    reference: str
    ratios: list = field(default_factory=list)

    def predict(self, cell, cfg) -> float:
        ar = int(cfg.action_repeat)
        train_steps = int(cfg.env_steps) // ar
        evals = int(cfg.env_steps) // int(cfg.train.eval_every_env_steps) + int(cfg.train.eval_at_start)
        eval_steps = evals * int(cfg.train.eval_episodes) * (EPISODE_ENV_STEPS // ar)
        updates = max(0, train_steps - int(cfg.train.warmup_agent_steps))
        ref = self.update_s[self.reference]
        step = max(self.seconds_per_agent_step, 1e-6)
        eval_step = max(step - ref, 0.25 * step)
        delta = self.update_s.get(cell.agent, ref) - ref
        return self.startup_s + train_steps * step + updates * delta + eval_steps * eval_step

    def estimate(self, cell, cfg) -> float:
        scale = max(statistics.median(self.ratios), 0.5) if self.ratios else SAFETY
        return self.predict(cell, cfg) * scale


def stop_all(procs: list[subprocess.Popen], grace: float = 10.0) -> None:
    """SIGINT to all first (ccfdm.train records status interrupted), then kill what is left after `grace`."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    end = time.time() + grace
    for proc in procs:
        try:
            proc.wait(max(0.0, end - time.time()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_queue(queue, slots: int, cores: list[int], device: str, levers: list[str], estimator: Estimator,
              stop_at: float, work: Path, log=print) -> dict:
    pending = list(queue)
    running: list[Run] = []
    finished, failed, stopped = [], [], []
    configs = {}

    def cfg_of(cell):  # what an estimate reads is the same for every seed of a task and method
        if (cell.task, cell.method) not in configs:
            configs[cell.task, cell.method] = compose_run(list(cell.overrides))
        return configs[cell.task, cell.method]

    free = list(cores[:slots])
    try:
        while pending or running:
            now = time.time()
            for r in list(running):
                if r.proc.poll() is None:
                    continue
                running.remove(r)
                free.append(r.core)
                took = now - r.started
                run = read_run(Path(r.cell.run_dir))
                if r.proc.returncode == 0 and run is not None and run.status == "finished":
                    finished.append((r, took))
                    estimator.ratios.append(took / max(estimator.predict(r.cell, cfg_of(r.cell)), 1e-6))
                    log(f"[window] finished {r.cell.run_dir} in {took:.0f} s (estimate {r.estimate_s:.0f} s)")
                else:
                    failed.append((r, took))
                    log(f"[window] {r.cell.run_dir}: exit {r.proc.returncode}, status {run.status if run else None}")
            if time.time() >= stop_at:
                stop_all([r.proc for r in running])
                for r in running:
                    stopped.append(r.cell.run_dir)
                    log(f"[window] deadline: stopped {r.cell.run_dir}")
                running.clear()
                break
            while free and pending:
                fits = next((q for q in pending
                             if time.time() + estimator.estimate(q[0], cfg_of(q[0])) <= stop_at), None)
                if fits is None:
                    break
                pending.remove(fits)
                cell, extra = fits
                core = free.pop(0)
                estimate_s = estimator.estimate(cell, cfg_of(cell))
                (work / "logs").mkdir(parents=True, exist_ok=True)
                proc = start_train([*cell.overrides, f"device={device}", *levers], core, work,
                                   work / "logs" / (cell.run_dir.replace("/", "_") + ".log"))
                running.append(Run(cell, extra, core, proc, time.time(), estimate_s))
                log(f"[window] started {cell.run_dir} on core {core} (estimate {estimate_s:.0f} s)")
            if not running:
                break  # nothing runs and nothing left fits before the deadline
            time.sleep(0.5)
    finally:  # an error or ^C of the window stops its runs too
        stop_all([r.proc for r in running])
    not_started = [c.run_dir for c, _ in pending]
    return {"finished": finished, "failed": failed, "stopped": stopped, "not_started": not_started}


# ---- 4. pack ---------------------------------------------------------------------------------------
def record_files(run_dir: Path, target_rel: str, provenance: dict, work: Path) -> dict[str, bytes]:
    """The run's records as the project will hold them (`landing.portable_records`: paths relative to the project,
    the scratch folder's named as such), the window's provenance in meta.json, keyed by their archive path."""
    files = portable_records(run_dir, target_rel, scratch=work)
    meta = json.loads(files[META_NAME])
    meta["window"] = provenance
    files[META_NAME] = sealed_meta_text(meta).encode()  # sealed again with the window's provenance in it
    return {f"{target_rel.removeprefix('results/')}/{name}": data for name, data in files.items()}


def _tar_bytes(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name, data in sorted(members.items()):
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode = len(data), int(time.time()), 0o644
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def pack(runs: list[dict[str, bytes]], window: dict, out: Path, max_bytes: int = ARCHIVE_MAX_BYTES,
         max_files: int = ARCHIVE_MAX_FILES) -> list[Path]:
    """Runs (each a {path: bytes} of its records) into as few tar.gz archives as fit `max_bytes` each, every
    archive with window.json; raises WindowError when they need more than `max_files` archives."""
    header = json.dumps(window, indent=1, default=str).encode()

    def archive_bytes(group: list[dict]) -> int:
        return len(_tar_bytes({"window.json": header, **{k: v for r in group for k, v in r.items()}}))

    groups: list[list[dict]] = []
    for run in runs:
        if archive_bytes([run]) > max_bytes:
            raise WindowError(f"pack: the records of {next(iter(run))} alone exceed {max_bytes} bytes")
        if groups and archive_bytes(groups[-1] + [run]) <= max_bytes:
            groups[-1].append(run)
        else:
            groups.append([run])
    if len(groups) > max_files:
        raise WindowError(f"pack: {len(runs)} runs need {len(groups)} archives of {max_bytes} bytes, over {max_files}")
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, group in enumerate(groups or [[]], 1):
        path = out / f"records-{k}.tar.gz"
        path.write_bytes(_tar_bytes({"window.json": header, **{n: d for r in group for n, d in r.items()}}))
        paths.append(path)
    (out / "window.json").write_bytes(header)
    return paths


# ---- the window --------------------------------------------------------------------------------------
def window_folders(out: Path, work: Path | None) -> tuple[Path, Path]:
    """The archives' folder (empty) and the scratch folder (a new temporary one unless given), both resolved;
    raises WindowError when the scratch folder would land inside the archives'."""
    out = Path(out).resolve()
    if out.exists() and any(out.iterdir()):
        raise WindowError(f"--out: {out} is not empty (a window writes its archives into an empty folder)")
    work = Path(work or tempfile.mkdtemp(prefix="ccfdm-window-")).resolve()
    if work == out or out in work.parents:
        raise WindowError("--work: the scratch folder (checkpoints, replay) must lie outside --out")
    return out, work


def bench_batch_sizes(tiny: bool) -> list[int]:
    """The batch sizes each agent's update is timed at (an agent's estimate reads the nearest)."""
    return [8] if tiny else [128, 512]


def speed_levers(first_cell, first_cfg, dev: torch.device) -> dict:
    """The card's levers, tried on the queue's first cell over the updates of one of its runs; on a CPU, off."""
    if dev.type != "cuda":
        return {name: {"on": False, "tried": False, "why": "CUDA levers: not on a CPU"}
                for name in ("tf32", "compile", "cuda_graphs")}
    agent_steps = int(first_cfg.env_steps) // int(first_cfg.action_repeat)
    updates_per_run = agent_steps - int(first_cfg.train.warmup_agent_steps)
    return try_levers(first_cell.agent, int(first_cfg.agent.batch_size), dev, updates_per_run, repeats=10)


def bench_window(queue, first_cfg, pre: dict, tiny: bool, work: Path, log=print) -> tuple[dict, dict, int]:
    """Step 2: the queued agents' update times, render speed, the speed levers and the env steps/s of concurrent
    runs of the queue's first cell. Returns the bench, the levers and how many runs at once train fastest."""
    dev = torch.device(pre["device"])
    cores = pre["cpu_cores"]
    if dev.type == "cpu":
        torch.set_num_threads(1)  # as the runs: one thread each
    agents = list(dict.fromkeys(c.agent for c, _ in queue))
    first_cell = queue[0][0]
    t = time.perf_counter()
    bench = {"update_s": bench_updates(agents, bench_batch_sizes(tiny), dev, repeats=1 if tiny else 5)}
    bench["render"] = bench_render(10 if tiny else 200)
    levers = speed_levers(first_cell, first_cfg, dev)
    levels = [n for n in CONCURRENCY_LEVELS if n <= len(cores)]
    first_overrides = [o for o in first_cell.overrides if not o.startswith("run_dir=")]
    bench["concurrency"] = bench_concurrency([*first_overrides, f"device={pre['device']}", *lever_overrides(levers)],
                                             levels, cores, work, seconds=3 if tiny else 8,
                                             startup_limit=120 if tiny else 180)
    by_level = bench["concurrency"]["levels"]
    slots = max(by_level, key=lambda n: by_level[n]["env_steps_per_s"])
    bench["seconds"] = round(time.perf_counter() - t, 1)
    log(f"[window] bench ({bench['seconds']} s): env steps/s by concurrent runs "
        f"{ {n: v['env_steps_per_s'] for n, v in by_level.items()} } -> {slots} at once; levers "
        f"{ {k: v['on'] for k, v in levers.items()} }")
    return bench, levers, slots


def window_estimator(queue, first_cfg, bench: dict, slots: int, tiny: bool) -> Estimator:
    """The estimator of the queue's runs: the first cell's measured speed at `slots` runs at once, each agent's
    update time at the benched batch size nearest its own."""
    batch_sizes = bench_batch_sizes(tiny)

    def agent_update_s(agent):
        b = int(compose([f"agent={agent}"]).agent.batch_size)
        nearest = min(batch_sizes, key=lambda x: abs(x - b))
        return bench["update_s"][f"{agent}@{nearest}"]

    agents = list(dict.fromkeys(c.agent for c, _ in queue))
    return Estimator(
        seconds_per_agent_step=int(first_cfg.action_repeat) / max(bench["concurrency"]["levels"][slots]["per_run"],
                                                                  1e-6),
        startup_s=bench["concurrency"]["startup_s"],
        update_s={a: agent_update_s(a) for a in agents}, reference=queue[0][0].agent)


def window_provenance(start: float, minutes: float, tiny: bool, pre: dict, levers: dict, slots: int) -> dict:
    """What every record of the window carries in its meta.json, and window.json begins with."""
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(start)), "minutes": minutes,
            "tiny": tiny, "device": pre["device"], "gpu": pre["gpu"], "driver": pre["driver"],
            "cuda": pre["cuda"], "gl_renderer": pre["gl_renderer"], "versions": pre["versions"],
            "speed_levers": {k: v["on"] for k, v in levers.items()}, "concurrent_runs": slots}


def finished_records(outcome: dict, provenance: dict, work: Path) -> list[dict[str, bytes]]:
    """Step 4's input: each finished run's records (record_files), with its core, extra overrides and time."""
    return [record_files(Path(r.cell.run_dir), f"results/runs/{Path(r.cell.run_dir).relative_to(work / 'runs')}",
                         {**provenance, "core": r.core, "extra_overrides": r.extra, "run_seconds": round(took, 1)},
                         work)
            for r, took in outcome["finished"]]


def window_summary(provenance: dict, pre: dict, bench: dict, levers: dict, outcome: dict, work: Path,
                   start: float) -> dict:
    """window.json: the provenance, the preflight and the bench, and what became of each queued run (paths
    relative to the window's runs)."""
    def rel(run_dir) -> str:
        return str(Path(run_dir).relative_to(work / "runs"))

    return {**provenance, "preflight": pre, "bench": bench, "levers": levers,
            "finished": [rel(r.cell.run_dir) for r, _ in outcome["finished"]],
            "failed": [rel(r.cell.run_dir) for r, _ in outcome["failed"]],
            "stopped_at_deadline": [rel(p) for p in outcome["stopped"]],
            "not_started": len(outcome["not_started"]), "work": str(work),
            "wall_s": round(time.time() - start, 1)}


def window(minutes: float, out: Path, device: str = "auto", tiny: bool = False, work: Path | None = None,
           log=print, max_archives: int = ARCHIVE_MAX_FILES, archive_bytes: int = ARCHIVE_MAX_BYTES) -> dict:
    """The four steps of the module's docstring within `minutes`; returns window.json's summary."""
    start = time.time()
    deadline = start + minutes * 60
    pack_reserve = 10 if tiny else 30
    stop_at = deadline - pack_reserve
    out, work = window_folders(out, work)
    os.environ["CCFDM_CACHE"] = str(work / "cache")  # the bench's conv-compute choices, shared with the runs
    pre = preflight(device, tiny)
    queue = window_queue(work / "runs", tiny)
    if not queue:
        raise WindowError("queue: every cell of the window's queue already has a finished run in results/runs")
    log(f"[window] preflight: {pre['device']} {pre['gpu'] or ''} driver {pre['driver']} | GL {pre['gl_renderer']} | "
        f"torch {pre['versions']['torch']} ({pre['seconds']} s)")

    first_cfg = compose_run(list(queue[0][0].overrides))
    bench, levers, slots = bench_window(queue, first_cfg, pre, tiny, work, log)
    estimator = window_estimator(queue, first_cfg, bench, slots, tiny)
    outcome = run_queue(queue, slots, pre["cpu_cores"], pre["device"], lever_overrides(levers), estimator, stop_at,
                        work, log=log)

    provenance = window_provenance(start, minutes, tiny, pre, levers, slots)
    packed = finished_records(outcome, provenance, work)
    summary = window_summary(provenance, pre, bench, levers, outcome, work, start)
    archives = pack(packed, summary, out, max_bytes=archive_bytes, max_files=max_archives)
    summary["archives"] = [p.name for p in archives]
    (out / "window.json").write_text(json.dumps(summary, indent=1, default=str) + "\n")
    log(f"[window] {len(packed)} finished runs in {', '.join(str(p) for p in archives)}; "
        f"{len(outcome['stopped'])} stopped at the deadline, {len(outcome['not_started'])} not started "
        f"({summary['wall_s']} s of {minutes * 60:.0f})")
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, required=True, help="the window's length, everything included")
    p.add_argument("--out", type=Path, required=True, help="an empty folder for the archives (at most 8 files)")
    p.add_argument("--device", default="auto", help="auto (the GPU; cpu with --tiny), cuda[:n] or cpu")
    p.add_argument("--tiny", action="store_true", help="the CPU path end to end: tiny runs, same archives")
    p.add_argument("--work", type=Path, default=None, help="scratch for the runs' checkpoints (default: a temp dir)")
    p.add_argument("--keep-work", action="store_true", help="leave the scratch folder (checkpoints, logs) behind")
    p.add_argument("--archives", type=int, default=ARCHIVE_MAX_FILES,
                   help=f"at most this many record archives (default {ARCHIVE_MAX_FILES}: with window.json, the 8 "
                        "files a lent machine returns)")
    p.add_argument("--archive-mib", type=float, default=ARCHIVE_MAX_BYTES / 2**20,
                   help=f"at most this size per archive (default {ARCHIVE_MAX_BYTES // 2**20} MiB)")
    args = p.parse_args(argv)
    for option, value in (("--minutes", args.minutes), ("--archives", args.archives),
                          ("--archive-mib", args.archive_mib)):
        if not value > 0:
            print(f"error: {option}: must be > 0, got {value}", file=sys.stderr)
            return 2
    try:
        summary = window(args.minutes, args.out, args.device, args.tiny, args.work, max_archives=args.archives,
                         archive_bytes=int(args.archive_mib * 2**20))
    except WindowError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.keep_work:
        shutil.rmtree(summary["work"], ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
