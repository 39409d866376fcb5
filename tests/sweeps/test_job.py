"""sweeps.job: the overrides a sweep's job runs a cell with."""

from sweeps.job import with_wandb_group


def test_a_sweeps_runs_share_the_sweeps_name_as_their_wandb_group_unless_a_cell_sets_one():
    cell = ["agent=ccfdm", "task=cartpole_swingup", "seed=1", "run_dir=r"]
    assert with_wandb_group(cell, "paper_grid") == cell + ["logger.wandb_group=paper_grid"]
    own = cell + ["logger.wandb_group=mine"]
    assert with_wandb_group(own, "paper_grid") == own
