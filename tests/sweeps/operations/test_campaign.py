"""The results campaign: queue order, one worker per store, a real tiny run harvested with portable paths."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from omegaconf import OmegaConf

from ccfdm.harness.provenance import thread_hours
from ccfdm.harness.recordings import final_recording_problems
from ccfdm.harness.run_record import check_finished_digests
from ccfdm.harness.runtime import cpu_platform
from sweeps.locks import flock, lock_holder_pid
from sweeps.operations import campaign

TINY = ["profile=tiny", "compute.conv_chunk=0", "compute.channels_last=false"]
CARTPOLE = "cartpole_swingup"  # the queue's task of the tests that train or stand in for runs


def test_queue_runs_the_specs_order_first_then_seed_by_seed_in_its_task_and_method_order(tmp_path):
    cells = campaign.queue(tmp_path, "cpu_campaign", {})
    order = [f"{c.task}/{c.method}/{c.seed}" for c in cells]
    spec = campaign.load_sweep_config("cpu_campaign")
    head = list(spec.queue.order)
    assert order[:len(head)] == head
    assert head[:3] == ["reacher_easy/ccfdm_code/1", "reacher_easy/curl/1", "cartpole_swingup/drqv2/1"]
    tasks, methods = list(spec.sweep.tasks), list(spec.sweep.methods)
    rest = [(c.seed, c.task, c.method) for c in cells[len(head):]]
    assert rest == sorted(rest, key=lambda stm: (stm[0], tasks.index(stm[1]), methods.index(stm[2]))), \
        "then seed by seed, in tasks' and methods' order"
    extra = list(spec.queue.extra)
    assert extra[0] == "cartpole_swingup/drqv2/1" and "drqv2" not in methods
    assert [o for o in order if "/drqv2/" in o] == extra[:1], "queue.extra adds that one run, no other drqv2 cell"
    seeds = {int(o.rsplit("/", 1)[1]) for o in extra[1:]}
    assert min(seeds) > max(spec.sweep.seeds) and set(extra[1:]) <= set(head), "seeds beyond the grid's, queued"
    assert len(order) == len(set(order)) == len(tasks) * len(methods) * len(spec.sweep.seeds) + len(extra)
    ablated = next(c for c in cells if c.method == "ccfdm_code+no_fdm")
    assert "agent.fdm=false" in ablated.overrides and "agent.curiosity=false" in ablated.overrides
    assert all("env_steps=100000" in c.overrides and f"task={c.task}" in c.overrides for c in cells)
    assert all(Path(c.run_dir).is_relative_to(tmp_path / "runs") for c in cells)
    assert campaign.settings("cpu_campaign") == {"workers": 2, "threads": 1}


@pytest.mark.parametrize("entry", ["ccfdm_code/2", "walker_walk/curl/1", "reacher_easy/drq9/1", "reacher_easy/curl/x"])
def test_a_queue_order_entry_outside_the_grid_is_refused_naming_the_field(monkeypatch, tmp_path, entry):
    spec = campaign.load_sweep_config("cpu_campaign")
    spec.queue.order = [entry]
    monkeypatch.setattr(campaign, "load_sweep_config", lambda name: spec)
    monkeypatch.setattr(campaign, "load_spec", lambda *a, **kw: OmegaConf.merge(spec, {"sweep": {
        "methods": ["curl"], "seeds": [1], "runs_root": str(tmp_path)}}))
    monkeypatch.setattr(campaign, "expand", lambda spec: [])
    with pytest.raises(ValueError, match=rf"queue\.order: '{entry}' is not <task>/<method>/<seed>"):
        campaign.queue(tmp_path, "cpu_campaign", {})


@pytest.mark.parametrize("queue, message", [
    ({"workers": 0}, r"queue\.workers: must be an integer >= 1, got 0"),
    ({"threads": 0}, r"queue\.threads: must be auto or an integer >= 1, got 0"),  # compute.threads' own check
    ({"threads": True}, r"queue\.threads: must be auto or an integer >= 1, got True"),
])
def test_bad_queue_settings_are_refused_naming_the_field(monkeypatch, queue, message):
    monkeypatch.setattr(campaign, "load_sweep_config", lambda name: OmegaConf.create({"queue": queue}))
    with pytest.raises(ValueError, match=message):
        campaign.settings("cpu_campaign")


def test_queue_extra_runs_are_validated_and_kept_only_where_a_selection_keeps_them(monkeypatch, tmp_path):
    keep = campaign.queue(tmp_path, "cpu_campaign", {"tasks": [CARTPOLE], "methods": ["drqv2"], "seeds": [1]})
    assert [c.run_dir for c in keep] == [str(tmp_path / "runs/cartpole_swingup/drqv2/100k/seed1")]
    assert "agent=drqv2" in keep[0].overrides and "env_steps=100000" in keep[0].overrides
    drop = campaign.queue(tmp_path, "cpu_campaign", {"tasks": [CARTPOLE], "methods": ["curl"], "seeds": [1]})
    assert [c.method for c in drop] == ["curl"]
    spec = campaign.load_sweep_config("cpu_campaign")
    spec.queue.extra = ["cartpole_swingup/drqv9/1"]
    monkeypatch.setattr(campaign, "load_spec", lambda *a, **kw: OmegaConf.merge(spec, {"sweep": {
        "tasks": [CARTPOLE], "methods": ["curl"], "seeds": [1], "runs_root": str(tmp_path)}}))
    with pytest.raises(ValueError, match=r"queue\.extra: 'cartpole_swingup/drqv9/1': sweep\.methods: .*unknown agent"):
        campaign.queue(tmp_path, "cpu_campaign", {})


def test_a_start_says_what_it_finds_of_the_runs_that_did_not_finish(tmp_path):
    cells = campaign.queue(tmp_path, "cpu_campaign", {"tasks": [CARTPOLE], "methods": ["rad", "curl", "sac_pixel"],
                                                      "seeds": [1]})
    for cell, status in zip(cells, ("running", "interrupted", "failed")):
        Path(cell.run_dir).mkdir(parents=True)
        (Path(cell.run_dir) / "meta.json").write_text(json.dumps({"status": status, "segments": [
            {"env_steps": [0, 20000]}]}))
    assert campaign.found_unfinished(cells) == [
        "cartpole_swingup/rad/100k/seed1: left running by a lost process; resumes from its checkpoint at env step "
        "20000",
        "cartpole_swingup/curl/100k/seed1: interrupted; resumes from its checkpoint at env step 20000",
        "cartpole_swingup/sac_pixel/100k/seed1: failed (not retried); skipped"]


def test_the_worker_trains_as_many_runs_at_once_as_its_slots_new_ones_at_the_campaigns_threads(
        tmp_path, monkeypatch):
    store, results = tmp_path / "store", tmp_path / "results_runs"
    selection = {"overrides": TINY, "tasks": [CARTPOLE], "methods": ["sac_pixel", "rad", "curl"], "seeds": [1],
                 "budget": 1000}
    store.mkdir()
    cells = campaign.queue(store, "cpu_campaign", selection)
    (store / "campaign.json").write_text(json.dumps({"sweep": "cpu_campaign", "selection": selection,
                                                     "runs": [c.run_dir for c in cells]}))
    live, most, argvs = set(), [0], []

    class Trained:  # stands in for ccfdm.train: lives until a second one has started (or 5 s)
        def __init__(self, argv, **kw):
            argvs.append(argv)
            live.add(self)
            most[0] = max(most[0], len(live))

        def wait(self):
            deadline = time.time() + 5
            while most[0] < 2 and time.time() < deadline:
                time.sleep(0.01)
            live.discard(self)
            return 0

    monkeypatch.setattr(campaign.subprocess, "Popen", Trained)
    assert campaign.worker(store, results) == 0
    assert most[0] == 2 and len(argvs) == 3, "two slots, three runs"
    assert all("compute.threads=1" in argv for argv in argvs), "new runs at the campaign's thread count"


def test_a_start_may_train_only_some_runs_alone_at_more_threads_and_the_next_start_sets_its_own_plan(
        tmp_path, monkeypatch, capsys):
    store, results = tmp_path / "store", tmp_path / "results_runs"
    args = ["--store", str(store), "--tasks", CARTPOLE, "--methods", "sac_pixel,rad,curl", "--seeds", "1",
            "--budget", "1000",
            *[f"--override={o}" for o in TINY]]

    class Worker:  # the background process `start` leaves; the test runs the worker in the foreground below
        pid = os.getpid()

        def __init__(self, argv, **kw):
            assert argv[-3:-2] == ["worker"]

    monkeypatch.setattr(campaign.subprocess, "Popen", Worker)
    only = "cartpole_swingup/curl/1,cartpole_swingup/sac_pixel/1"
    assert campaign.main(["start", *args, "--only", only, "--workers", "1", "--threads", "2"]) == 0
    assert f"1 at once, new runs at 2 threads, only {only.replace(',', ', ')}" in capsys.readouterr().out
    live, most, trained = set(), [0], []

    class Trained:  # stands in for ccfdm.train
        def __init__(self, argv, **kw):
            trained.append(argv)
            live.add(self)
            most[0] = max(most[0], len(live))

        def wait(self):
            time.sleep(0.05)
            live.discard(self)
            return 0

    monkeypatch.setattr(campaign.subprocess, "Popen", Trained)
    assert campaign.worker(store, results) == 0
    assert [next(a for a in argv if a.startswith("agent=")) for argv in trained] == ["agent=sac_pixel", "agent=curl"]
    assert most[0] == 1 and all("compute.threads=2" in argv for argv in trained), "alone, at the start's threads"
    campaign.status(store, results)
    assert f"plan of its last start: 1 at once, new runs at 2 threads, only {only.replace(',', ', ')}" in \
        capsys.readouterr().out
    monkeypatch.setattr(campaign.subprocess, "Popen", Worker)
    assert campaign.main(["start", *args]) == 0
    assert json.loads((store / "campaign.json").read_text())["plan"] == {"workers": 2, "threads": 1, "only": None}


@pytest.mark.parametrize("plan, message", [
    (["--only", "cartpole_swingup/rad/9"],
     r"--only: 'cartpole_swingup/rad/9' is not <task>/<method>/<seed> of a run in this campaign's queue"),
    (["--only", "rad/1"], r"--only: 'rad/1' is not <task>/<method>/<seed>"),
    (["--workers", "0"], r"--workers: must be an integer >= 1, got 0"),
    (["--threads", "two"], r"--threads: must be auto or an integer >= 1, got 'two'"),
])
def test_a_bad_plan_is_refused_naming_the_option_before_anything_is_written(tmp_path, capsys, plan, message):
    store = tmp_path / "store"
    assert campaign.main(["start", "--store", str(store), "--seeds", "1", *plan]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert re.search(message, line) and not store.exists()


def test_log_lines_of_the_slots_threads_stay_whole(monkeypatch):
    import threading

    class SlowStream:  # each write gives up the GIL, as a write to a busy log file can
        def __init__(self):
            self.text = ""

        def write(self, text):
            time.sleep(0.001)
            self.text += text

        def flush(self):
            pass

    stream = SlowStream()
    monkeypatch.setattr(campaign.sys, "stdout", stream)
    threads = [threading.Thread(target=lambda k=k: [campaign.log(f"slot {k} line {i}") for i in range(20)])
               for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    lines = stream.text.splitlines()
    assert len(lines) == 80 and stream.text.endswith("\n")
    assert all(line.startswith("[campaign] ") and line.split(" ", 3)[3].startswith("slot ") for line in lines)
    assert sorted(line.split(" ", 3)[3] for line in lines) == sorted(f"slot {k} line {i}" for k in range(4)
                                                                     for i in range(20))


def test_a_second_start_while_a_worker_runs_does_nothing(tmp_path, monkeypatch, capsys):
    spawned = []
    monkeypatch.setattr(campaign.subprocess, "Popen", lambda *a, **k: spawned.append(a))
    store = tmp_path / "store"
    store.mkdir()
    with flock(store / "campaign.lock") as got:  # a live worker holds the store
        assert got
        assert campaign.main(["start", "--store", str(store), "--seeds", "1"]) == 0
    assert spawned == [] and "already running" in capsys.readouterr().out
    assert campaign.main(["start", "--store", str(store), "--seeds", "2"]) == 2, "another selection: refused"
    assert "--store" in capsys.readouterr().err
    state = json.loads((store / "campaign.json").read_text())
    del state["selection"]["tasks"]  # a store recorded before tasks were selectable: it selected all of them
    (store / "campaign.json").write_text(json.dumps(state))
    with flock(store / "campaign.lock"):
        assert campaign.main(["start", "--store", str(store), "--seeds", "1"]) == 0
    assert "already running" in capsys.readouterr().out


def test_bad_selection_is_refused_before_anything_is_written(tmp_path, capsys):
    store = tmp_path / "store"
    assert campaign.main(["start", "--store", str(store), "--methods", "ccfdm+nothing"]) == 2
    assert "sweep.methods" in capsys.readouterr().err and not store.exists()


def test_runs_committed_in_results_already_are_not_trained_again(tmp_path, monkeypatch, capsys):
    store, results = tmp_path / "store", tmp_path / "results_runs"
    selection = {"overrides": TINY, "tasks": [CARTPOLE], "methods": ["sac_pixel", "rad"], "seeds": [1],
                 "budget": 1000}
    store.mkdir()
    cells = campaign.queue(store, "cpu_campaign", selection)
    (store / "campaign.json").write_text(json.dumps({"sweep": "cpu_campaign", "selection": selection,
                                                     "runs": [c.run_dir for c in cells]}))
    for cell, recorded in zip(cells, (cells[0].fingerprint(), "another config")):
        target = results / Path(cell.run_dir).relative_to(store / "runs")
        target.mkdir(parents=True)
        (target / "meta.json").write_text(json.dumps({"status": "finished", "config_fingerprint": recorded,
                                                      "env_steps": 1000, "final_eval": 12.5}))
    trained = []

    class Trained:  # stands in for the ccfdm.train process
        def __init__(self, argv, **kw):
            trained.append(next(a for a in argv if a.startswith("agent=")))

        def wait(self):
            return 0

    monkeypatch.setattr(campaign.subprocess, "Popen", Trained)
    assert [c.method for c in cells] == ["sac_pixel", "rad"]
    assert campaign.worker(store, results) == 0
    assert trained == ["agent=rad"], "the committed run of the same config is skipped; another config's is not"
    assert "finished and committed already (final eval 12.5" in capsys.readouterr().out
    campaign.status(store, results)
    rows = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines()
            if line.startswith("cartpole_swingup/")}
    assert rows["cartpole_swingup/sac_pixel/1k/seed1"][:3] == ["committed", "1000", "12.5"]
    assert rows["cartpole_swingup/rad/1k/seed1"] == ["queued"]


def test_a_committed_run_whose_config_lacks_or_has_a_setting_added_or_left_out_since_is_not_trained_again(tmp_path):
    """An ablation that leaves out a setting it makes dead changes the fingerprint of its preset, not what its
    committed run computed; a setting of another value is another config."""
    store, results = tmp_path / "store", tmp_path / "results_runs"
    selection = {"overrides": TINY, "tasks": [CARTPOLE], "methods": ["sac_pixel", "rad"], "seeds": [1],
                 "budget": 1000}
    store.mkdir()
    cells = campaign.queue(store, "cpu_campaign", selection)
    for cell, change in zip(cells, ({"curl_weight": 0.2}, {"batch_size": 9})):
        target = results / Path(cell.run_dir).relative_to(store / "runs")
        target.mkdir(parents=True)
        settings = cell.settings()
        settings["agent"].update(change)
        del settings["agent"]["init_temperature"]  # a setting added after the run trained
        (target / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(settings)))
        (target / "meta.json").write_text(json.dumps({"status": "finished", "config_fingerprint": "before",
                                                      "env_steps": 1000, "final_eval": 12.5}))
    left_out, other_value = (campaign.committed(c, store, results) for c in cells)
    assert left_out is not None and left_out["final_eval"] == 12.5
    assert other_value is None


@pytest.mark.integration
def test_a_tiny_campaign_trains_keeps_the_networks_and_harvests_portable_records(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("RERUN", raising=False)  # the slot records the final agent (conftest turns Rerun off)
    store, results = tmp_path / "store", tmp_path / "results_runs"
    args = ["--store", str(store), "--tasks", CARTPOLE, "--methods", "sac_pixel", "--seeds", "1", "--budget", "1000",
            *[f"--override={o}" for o in TINY]]
    selection = {"overrides": TINY, "tasks": [CARTPOLE], "methods": ["sac_pixel"], "seeds": [1], "budget": 1000}
    store.mkdir()  # what `start` writes before it leaves the worker in the background; here it runs in the foreground
    cells = campaign.queue(store, "cpu_campaign", selection)
    (store / "campaign.json").write_text(json.dumps({"sweep": "cpu_campaign", "selection": selection,
                                                     "runs": [c.run_dir for c in cells]}))
    assert campaign.worker(store, results) == 0
    run_dir = Path(cells[0].run_dir)
    assert (run_dir / "final_agent.pt").exists()
    rows = (run_dir / "generalization.csv").read_text().splitlines()
    assert rows[0].startswith("setting,") and len(rows) == 1 + 7, "evaluated under every setting from final_agent.pt"
    assert [p.name for p in (run_dir / "checkpoints").iterdir()] == [".sweep.lock"], "replay and optimizers dropped"
    campaign.main(["status", *args[:2]])
    out = capsys.readouterr().out
    assert "cartpole_swingup/sac_pixel/1k/seed1" in out and "finished" in out and "machine load" in out
    [target] = campaign.harvest(store, results)
    assert sorted(p.name for p in target.iterdir()) == ["config.yaml", "eval.csv", "generalization.csv",
                                                        "generalization.json", "meta.json", "rerun", "train.csv"]
    assert [p.name for p in (target / "rerun").iterdir()] == ["final.rrd"], "the final agent's one episode"
    assert final_recording_problems(target) == [], "its size and provenance, as make check-results checks them"
    for name in ("config.yaml", "meta.json", "generalization.json"):
        text = (target / name).read_text()
        assert str(tmp_path) not in text and str(campaign.PROJECT_ROOT) not in text, f"{name} has absolute paths"
    meta = json.loads((target / "meta.json").read_text())
    assert meta["status"] == "finished" and len(meta["segments"]) == 1
    check_finished_digests(target, meta)  # the records landed are those meta.json vouches for: the table takes them
    assert meta["config_fingerprint"] == cells[0].fingerprint(), "the cell names the fingerprint its run records"
    assert campaign.harvest(store, results) == [], "harvested once"
    campaign.status(store, results)
    [line] = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("cartpole_swingup/sac_pixel/1k/")]
    assert line.split()[1:3] == ["committed", "1000"], "nothing left to harvest"
    page = (tmp_path / "campaign.md").read_text()  # beside results_runs/, as results/campaign.md is
    [line] = [ln for ln in page.splitlines() if ln.startswith("| cartpole_swingup/sac_pixel/1k/seed1 ")]
    cells_of = [c.strip() for c in line.strip("|").split("|")]
    assert cells_of[1:3] == ["committed", "1000"] and cells_of[8] == str(meta["threads"]), \
        "a finished run whose records are in results/runs reads as committed, as one harvested by another store"
    assert cells_of[4:6] == ["-", "-"], "a committed run has no pace or ETA"
    assert cells_of[7] == f"{thread_hours(meta):.1f}", "its CPU hours, from its record"
    assert cells_of[9] == meta["cpu_platform"] == cpu_platform()
    assert cells_of[10] == f"{meta['segments'][0]['commit'][:10]}: 0-1000"
    assert str(tmp_path) not in page and str(campaign.PROJECT_ROOT) not in page, "no paths of this machine"
    # the final networks load into a fresh agent of the same config
    import torch

    saved = torch.load(run_dir / "final_agent.pt", weights_only=False)
    assert saved["env_step"] == 1000 and "optimizers" not in saved["agent"]


def test_status_without_a_campaign_says_so(tmp_path, capsys):
    assert campaign.main(["status", "--store", str(tmp_path / "none")]) == 0
    assert "no campaign" in capsys.readouterr().out


def test_status_names_the_live_worker_by_the_pid_its_lock_holds(tmp_path):
    lock = tmp_path / "campaign.lock"
    assert lock_holder_pid(lock) is None  # no lock file
    with flock(lock, owner_note=True) as got:
        assert got and lock_holder_pid(lock) == os.getpid()
    assert lock_holder_pid(lock) is None  # released: the note left behind names no live holder


def test_the_worker_runs_at_the_lowest_priority_in_its_own_session():
    # As `start` leaves it: a new session (it outlives the shell) at nice 19, its session's scheduling group too.
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"], start_new_session=True,
                            preexec_fn=campaign.lowest_priority)
    try:
        time.sleep(0.5)
        assert os.getpriority(os.PRIO_PROCESS, proc.pid) == 19
        autogroup = Path(f"/proc/{proc.pid}/autogroup")
        if autogroup.exists():  # Linux with autogroup scheduling: nice alone would rank only inside the session
            assert autogroup.read_text().split()[-1] == "19", autogroup.read_text()
            assert autogroup.read_text() != Path("/proc/self/autogroup").read_text()
    finally:
        proc.kill()
        proc.wait()


# Two processes that spin for seconds want both cores to themselves: the system tier runs it alone, before the rest of
# the tier (`alone`), whose workers would take the cores they measure, as the fast tier's would.
@pytest.mark.system
@pytest.mark.alone
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="two spinning processes need two cores")
def test_cores_in_use_tells_the_campaigns_processes_from_the_others():
    # A sleeping "worker" whose child spins (as the worker and its run), and a spinning process outside it.
    spin = [sys.executable, "-c", "while True: pass"]
    worker = subprocess.Popen([sys.executable, "-c", f"import subprocess; subprocess.run({spin!r})"])
    other = subprocess.Popen(spin)
    try:
        time.sleep(1.0)  # the worker's child exists
        use = campaign.cores_in_use(worker.pid, seconds=2.0)
    finally:
        for proc in (worker, other):
            for child in psutil.Process(proc.pid).children(recursive=True):
                child.kill()
            proc.kill()
            proc.wait()
    assert use["campaign"] > 0.5 and use["other"] > 0.5, use  # one spinning process each
    assert campaign.cores_in_use(worker.pid) is None  # the worker is gone


@pytest.mark.integration
def test_stop_checkpoints_the_running_run_at_an_episode_end_and_the_worker_exits(tmp_path, capsys):
    store = tmp_path / "store"
    selection = {"overrides": ["profile=tiny"], "tasks": [CARTPOLE], "methods": ["sac_pixel"], "seeds": [1],
                 "budget": 4000}
    store.mkdir()
    cells = campaign.queue(store, "cpu_campaign", selection)
    (store / "campaign.json").write_text(json.dumps({"sweep": "cpu_campaign", "selection": selection,
                                                     "runs": [c.run_dir for c in cells]}))
    worker = subprocess.Popen([sys.executable, "-m", "sweeps.operations.campaign", "worker", "--store", str(store)],
                              cwd=campaign.PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run_dir = Path(cells[0].run_dir)
    deadline = time.time() + 300
    while not ((run_dir / "eval.csv").exists() and len((run_dir / "eval.csv").read_text().splitlines()) >= 3):
        assert time.time() < deadline and worker.poll() is None, "the run never reached its evaluation at 1000"
        time.sleep(0.5)
    assert campaign.main(["stop", "--store", str(store), "--timeout", "300"]) == 0
    assert worker.wait(timeout=30) == 0 and "stopped" in capsys.readouterr().out
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "interrupted"
    (segment,) = meta["segments"]
    assert 1000 <= segment["env_steps"][1] < 4000, "checkpointed where it stopped"
    campaign.main(["status", "--store", str(store)])
    [line] = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("cartpole_swingup/")]
    assert line.split()[1:3] == ["interrupted", str(segment["env_steps"][1])], "status shows the checkpoint's step"
    pace, eta = line.split()[4:6]
    assert float(pace) > 0 and re.fullmatch(r"\d+h\d\dm", eta), "its pace and ETA at the pace of its last segment"
    assert not (store / "STOP").exists() and not (run_dir / "STOP").exists()
    campaign.progress_page(store, tmp_path / "results_runs")
    [row] = [ln for ln in (tmp_path / "campaign.md").read_text().splitlines() if ln.startswith("| cartpole_swingup/")]
    assert [c.strip() for c in row.strip("|").split("|")][1:6] == ["interrupted", str(segment["env_steps"][1]),
                                                                   line.split()[3], pace, eta], \
        "the page a sitting commits shows the run's progress as the status does"


def test_eta_pace_is_the_recent_one_not_the_segments_average_with_its_warm_up():
    # warm-up: 8000 env steps in 100 s; then 2000 env steps per 400 s (5 env steps/s)
    rows, t = [], 100.0
    for step in range(10000, 20001, 2000):
        t += 400.0
        rows.append({"env_step": str(step), "steps_per_s": str(round(step / t, 2))})
    assert float(rows[-1]["steps_per_s"]) == 8.0, "the segment's average includes the fast warm-up"
    assert campaign.recent_speed(rows, 0) == pytest.approx(5.0, rel=1e-3)
    # after a resume at 14000, only the rows of the new segment count
    resumed = [{"env_step": "16000", "steps_per_s": "4.0"}, {"env_step": "18000", "steps_per_s": "4.0"}]
    assert campaign.recent_speed(rows[:3] + resumed, 14000) == pytest.approx(4.0)
    assert campaign.recent_speed(resumed[:1], 14000) != campaign.recent_speed(resumed[:1], 14000), "NaN: one row"
