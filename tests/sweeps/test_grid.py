"""Sweep configs compose: every cell of every sweep resolves to a valid run config (no training).

The per-method test is parametrized over the final method list, so while agents are still being
added the failures name exactly the missing agent configs (e.g. `[ccfdm]`, `[curl]`); the
`present` tests pass on the agents that exist now (sac_pixel, sac_state)."""

import pytest

from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.benchmark import PAPER_TASKS
from sweeps.grid import expand, load_spec, load_sweep_config, make_plan, sweep_names

FINAL_AGENTS = agent_names()  # the registry, in its order
ABLATION_METHODS = ["ccfdm+no_curiosity", "ccfdm+no_fdm", "ccfdm+similarity_bilinear", "ccfdm+similarity_dot",
                    "ccfdm+batch_size_128", "ccfdm+batch_size_256", "ccfdm+batch_size_512"]
SWEEPS = ["paper_grid", "no_curiosity", "no_fdm", "similarity", "batch_size", "all_ablations"]


def test_sweep_names():
    assert set(sweep_names()) == set(SWEEPS), "make sweep offers the sweeps, not the tools' queues"
    spec = load_spec("paper_grid")
    assert set(spec.sweep.methods) <= set(FINAL_AGENTS), "the paper grid's methods are agents of the registry"
    assert tuple(spec.sweep.tasks) == PAPER_TASKS
    assert list(spec.sweep.seeds) == [1, 2, 3, 4, 5] and spec.sweep.budget == 500_000


@pytest.mark.parametrize("method", FINAL_AGENTS + ABLATION_METHODS)
def test_every_cell_composes_and_validates(method):
    """All six tasks x five seeds of this method: composed through Hydra, validated, deterministic dirs."""
    cells = expand(load_spec("paper_grid", methods=[method]))
    assert len(cells) == 6 * 5
    for c in cells:
        assert c.run_dir == f"results/runs/{c.task}/{c.method}/500k/seed{c.seed}"
        assert f"seed={c.seed}" in c.overrides and "env_steps=500000" in c.overrides
        if c.ablation:  # the label differs from plain ccfdm, through the top-level `ablation` key
            assert c.method == f"ccfdm+{c.ablation}" and f"ablation={c.ablation}" in c.overrides
        else:
            assert not any(o.startswith("ablation=") for o in c.overrides)
    assert len({c.run_dir for c in cells}) == len(cells)


@pytest.mark.parametrize("sweep", SWEEPS)
def test_sweep_cell_counts(sweep):
    spec = load_spec(sweep)
    named = list(dict.fromkeys(str(m) for m in spec.sweep.methods))  # the sweep file's methods
    cells = expand(spec, validate=False)
    methods = {c.method for c in cells}
    assert len(cells) == 6 * 5 * len(methods)
    # a variant equal to ccfdm's default is the plain ccfdm run (similarity_bilinear, batch_size_512): shared with it
    assert methods <= set(named) | {"ccfdm"}
    assert all(m.startswith("ccfdm+") for m in set(named) - methods), "only a ccfdm variant may be shared"
    if sweep == "all_ablations":
        assert "ccfdm" in methods and "ccfdm+similarity_dot" in methods and "ccfdm+no_fdm" in methods


def test_the_paper_grid_names_the_papers_methods_not_the_whole_registry():
    """Table 1's grid: the paper's methods this suite implements, and RAD; an agent added to the registry (or one on
    a protocol of its own, drqv2) joins it only by being named."""
    assert [str(m) for m in load_spec("paper_grid").sweep.methods] == ["ccfdm", "ccfdm_code", "curl", "drq", "rad",
                                                                      "sac_pixel", "sac_state"]
    assert {c.method for c in expand(load_spec("paper_grid", methods=["drqv2"], seeds=[1]))} == {"drqv2"}


def test_present_agents_compose():
    """What runs today: the paper grid restricted to the agents that exist."""
    cells = expand(load_spec("paper_grid", methods=["sac_pixel", "sac_state"], budget=100_000))
    assert len(cells) == 6 * 2 * 5
    assert {c.run_dir.split("/")[-2] for c in cells} == {"100k"}


def test_default_valued_ablation_is_shared(tmp_path):
    """An ablation equal to the agent's defaults is the plain run (not a second copy of it)."""
    methods = ["sac_state", "sac_state+batch_size_128", "sac_state+batch_size_256"]
    cells = expand(load_spec("paper_grid", methods=methods, tasks=["cartpole_swingup"], seeds=[1]))
    assert [c.method for c in cells] == ["sac_state", "sac_state+batch_size_256"]  # _sac_core's batch is 128


def test_slurm_and_joblib_launcher_configs():
    cfg = load_sweep_config("paper_grid", ["hydra/launcher=slurm", "hydra.launcher.partition=gpu"])
    lc = cfg.hydra.launcher
    assert "SlurmLauncher" in lc._target_ and lc.partition == "gpu" and lc.gpus_per_node == 1
    assert lc.max_num_timeout > 0 and lc.array_parallelism > 0 and lc.timeout_min > 0
    cfg = load_sweep_config("paper_grid", ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"])
    assert "Joblib" in cfg.hydra.launcher._target_
    assert str(cfg.hydra.sweep.dir).startswith("results/sweeps/paper_grid/")


def test_plan_of_an_empty_root(tmp_path):
    cells = expand(load_spec("paper_grid", methods=["sac_state"], tasks=["walker_walk"], runs_root=str(tmp_path)))
    plan = make_plan(cells, tmp_path)
    assert [s.state for s in plan.states] == ["new"] * 5


def test_one_compose_per_task_and_method_names_every_seeds_fingerprint(tmp_path):
    from omegaconf import OmegaConf

    from ccfdm.harness.provenance import config_fingerprint
    from sweeps.compose import compose_run

    spec = load_spec("all_ablations", tasks=["cartpole_swingup"], seeds=[1, 2], runs_root=str(tmp_path))
    cells = expand(spec)
    for cell in cells[:4]:
        composed = config_fingerprint(OmegaConf.to_container(compose_run(list(cell.overrides)), resolve=True))
        assert cell.config_fingerprint == cell.fingerprint() == composed, cell.run_dir
