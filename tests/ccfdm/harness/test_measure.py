"""The bound of an update: its conv passes times the trunk's measured time per pass."""

import torch

from ccfdm.harness import measure


def test_the_bound_is_the_passes_times_a_pass_and_every_pixel_update_sits_above_it():
    assert measure.conv_bound((4.5, 2), (0.1, 0.2)) == 4.5 * 0.1 + 2 * 0.2
    row = measure.bench_agent("rad", 8, torch.device("cpu"), n=1)
    assert (row["conv_forwards_per_update"], row["conv_backwards_per_update"]) == (3.5, 1)
    bound = measure.conv_bound((3.5, 1), (row["trunk_forward_s"], row["trunk_backward_s"]))
    assert abs(row["conv_bound_s"] - bound) < 1e-3, "the bound of the recorded pass times (rounded to 0.1 ms)"
    assert row["update_over_bound"] > 1.0, "an update does its conv passes and more"
