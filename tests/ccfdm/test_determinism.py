"""What every agent computes, pinned: a short real run per agent from a fixed seed, compared with values
committed beside this file (`determinism.json`).

Refactors keep this green. A deliberate change of an agent's math regenerates the values in the same
commit (`.venv/bin/python -m tests.ccfdm.test_determinism [agent ...]`) and says why in the commit message; a
campaign run resumed across commits is valid only while its agent's values are unchanged.

Every agent of the registry is run; one with no values on any platform fails, saying how to make them. CPU float
sums follow the kernels, so the values are pinned per CPU platform (vendor, ATen's vector ISA, torch
build: `ccfdm.harness.runtime.cpu_platform`); an agent with values on other platforms only is skipped, saying so.
Regenerating an agent whose values changed on this platform drops its values on the other platforms (stale:
the math changed), and regenerating on a new platform adds its values beside the others.

Each run: cartpole_swingup, seed 7, 1920 env steps (240 agent steps at the protocol's action repeat 8, 200
updates at batch 8 after a 40-step warm-up; drqv2: 960 agent steps at its repeat 2, an update every 2nd), 56x56
crops of 64x64 frames (56x56 frames for the agents without crops), MLPs 128 wide, one evaluation episode at 0,
960 and 1920 env steps, the plain conv trunk, one CPU thread. Compared: the
evaluation returns exactly (a CPU run repeats), and per parameter tensor of the final checkpoint its
sum, its sum of absolute values and eight fixed entries, within 1e-5.
"""

import csv
import json
import sys
from pathlib import Path

import pytest
import torch

from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.runtime import cpu_platform
from tests.tiny_configs import tiny_overrides

VALUES = Path(__file__).with_name("determinism.json")
AGENTS = tuple(agent_names())
ATOL = 1e-5


def pinned_overrides(run_dir, agent) -> list[str]:
    """The pinned run's command line: 1920 env steps, evaluated at 0, 960 and 1920, a checkpoint at the first episode
    end past 960 (tests/ccfdm/test_train.py resumes from it) and at the end; fixed conv compute."""
    return tiny_overrides(
        run_dir, "seed=7", "train.eval_every_env_steps=960", "train.checkpoint_every_env_steps=960",
        "train.log_every_updates=100", "agent.hidden_dim=128", "compute.conv_chunk=0", "compute.channels_last=false",
        agent=agent, env_steps=1920)


def pinned_cfg(run_dir, agent):
    from ccfdm.harness.hydra_config import compose

    return compose(pinned_overrides(run_dir, agent))


def digest(state: dict) -> dict:
    """Per tensor: [sum, sum of |x|, eight entries at fixed strides] of every floating-point tensor."""
    out = {}
    for name, tensor in sorted(state.items()):
        if not torch.is_tensor(tensor) or not tensor.is_floating_point():
            continue
        flat = tensor.detach().double().flatten()
        picks = torch.linspace(0, flat.numel() - 1, 8).long()
        out[name] = [flat.sum().item(), flat.abs().sum().item()] + flat[picks].tolist()
    return out


def run_pinned(agent: str, tmp: Path) -> dict:
    from ccfdm.harness.loop import run

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        record = run(pinned_cfg(tmp / agent, agent))
    finally:
        torch.set_num_threads(threads)
    with open(record.dir / "eval.csv") as f:
        rows = list(csv.DictReader(f))
    state = torch.load(record.checkpoint_path, map_location="cpu", weights_only=False)["agent"]
    params = {}
    for module, sd in state["modules"].items():
        params.update({f"{module}.{k}": v for k, v in sd.items()})
    if "log_alpha" in state:  # SAC's temperature
        params["log_alpha"] = state["log_alpha"]
    if state.get("extra", {}).get("W") is not None:
        params["W"] = state["extra"]["W"]
    return {"eval_returns": [r["episode_returns"] for r in rows], "updates": state["num_updates"],
            "parameters": digest(params)}


@pytest.mark.integration
@pytest.mark.parametrize("agent", AGENTS)
def test_agent_computes_what_it_computed_when_the_values_were_committed(agent, pinned_run):
    pinned = json.loads(VALUES.read_text())
    if not any(agent in platform for platform in pinned.values()):
        pytest.fail(f"{agent} has no pinned values on any platform: run `.venv/bin/python -m "
                    f"tests.ccfdm.test_determinism {agent}` and commit {VALUES.name}")
    committed = pinned.get(cpu_platform(), {}).get(agent)
    if committed is None:
        pytest.skip(f"no values of {agent} pinned for {cpu_platform()} (python -m tests.ccfdm.test_determinism "
                    f"{agent}, on the commit whose math they hold)")
    now = pinned_run(agent).values  # run_pinned's, trained once per session (tests/conftest.py)
    assert now["updates"] == committed["updates"]
    assert now["eval_returns"] == committed["eval_returns"], "evaluation returns changed"
    assert now["parameters"].keys() == committed["parameters"].keys()
    for name, values in committed["parameters"].items():
        for i, (a, b) in enumerate(zip(now["parameters"][name], values)):
            scale = max(1.0, abs(values[1])) if i == 0 else (max(1.0, abs(b)) if i == 1 else 1.0)
            assert abs(a - b) <= ATOL * scale, f"{name}[{i}]: {a} now, {b} committed"


if __name__ == "__main__":  # regenerate the committed values (a deliberate change of the math)
    import tempfile

    from ccfdm.harness.envs import configure_gl

    configure_gl()
    with tempfile.TemporaryDirectory() as tmp:
        values = {agent: run_pinned(agent, Path(tmp)) for agent in (sys.argv[1:] or AGENTS)}
    pinned = json.loads(VALUES.read_text()) if VALUES.exists() else {}
    here = pinned.setdefault(cpu_platform(), {})
    for agent, now in values.items():
        if agent in here and here[agent] != now:  # the math changed: other platforms' values are stale
            for other in pinned.values():
                other.pop(agent, None)
        pinned[cpu_platform()][agent] = now
    VALUES.write_text(json.dumps(pinned, indent=1, sort_keys=True) + "\n")
    print(VALUES)
