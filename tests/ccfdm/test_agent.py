"""CCFDM: Eq. 6 and Eq. 9 by hand, what trains what, and the optimised update equal to the
official code's update written out pass by pass."""

import copy
import functools
import math

import pytest
import torch

from ccfdm.agent import curiosity_reward, fdm_prediction_error
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.replay import FixedBatchReplay
from ccfdm.reference_update import reference_update

OBS = (9, 64, 64)


def test_fdm_error_measures():
    p = torch.tensor([[3.0, 4.0], [1.0, 0.0]])
    k = torch.tensor([[0.0, 0.0], [0.0, 1.0]])
    assert torch.allclose(fdm_prediction_error(p, k, "l2"), torch.tensor([[5.0], [math.sqrt(2)]]))
    assert torch.allclose(fdm_prediction_error(p[1:], k[1:], "cosine"), torch.tensor([[1.0]]))


def test_curiosity_reward_normalisation_and_decay():
    error = torch.tensor([[1.0], [2.0]])
    r = curiosity_reward(error, max_error=torch.tensor(2.0), max_extrinsic=torch.tensor(4.0),
                         env_step=100_000, weight=0.2, decay=1e-5)
    assert torch.allclose(r, 0.2 * math.exp(-1.0) * error / 2.0 * 4.0)
    r0 = curiosity_reward(error, torch.tensor(2.0), torch.tensor(4.0), 0, 0.2, 2e-5)
    r500k = curiosity_reward(error, torch.tensor(2.0), torch.tensor(4.0), 500_000, 0.2, 2e-5)
    assert torch.allclose(r500k, r0 * math.exp(-10)), "the paper's gamma: weight ~0 at 500k"


@pytest.fixture
def batch(random_batch):
    """batch(seed=0): 12 random transitions, actions in [-1, 1), rewards in [0, 3)."""
    return functools.partial(random_batch, batch_size=12, obs_shape=OBS, reward_high=3.0)


def make(preset, *overrides, **over):
    cfg = compose([f"agent={preset}", "task=cartpole_swingup", "agent.crop_size=56", "agent.hidden_dim=64",
                   "agent.batch_size=12", *overrides] + [f"agent.{k}={v}" for k, v in over.items()])
    torch.manual_seed(0)
    from ccfdm.harness.validation import instantiate_agent

    return instantiate_agent(cfg, OBS, (1,), "cpu")


def test_running_maxima_update_and_persist(batch):
    agent = make("ccfdm_code")
    agent.update(FixedBatchReplay(batch()), env_step=0)
    assert float(agent.max_extrinsic) == pytest.approx(float(batch().reward.max()))
    assert float(agent.max_error) > 1e-6
    before = float(agent.max_error)
    small = batch(seed=1)._replace(reward=torch.zeros(12, 1))
    agent.update(FixedBatchReplay(small), env_step=0)
    assert float(agent.max_error) >= before and float(agent.max_extrinsic) >= float(batch().reward.max())


@pytest.mark.parametrize("preset", ["ccfdm", "ccfdm_code"])
def test_intrinsic_reward_reaches_the_td_target_and_nothing_else(preset, monkeypatch, batch):
    agent = make(preset)
    seen = []
    real = agent.td_target

    def spy(reward, discount, next_obs, z):
        seen.append(reward.clone())
        return real(reward, discount, next_obs, z)

    monkeypatch.setattr(agent, "td_target", spy)
    replay = FixedBatchReplay(batch())
    stored_reward = replay.batch.reward.clone()
    metrics = agent.update(replay, env_step=1000)
    r_i = seen[0] - replay.batch.reward
    assert torch.all(r_i > 0), "curiosity adds a positive bonus to the TD target's reward"
    assert float(metrics["intrinsic_reward"]) == pytest.approx(float(r_i.mean()), rel=1e-5)
    assert torch.equal(replay.batch.reward, stored_reward), "the stored (extrinsic) reward is unchanged"
    off = make(preset, curiosity=False)
    seen.clear()
    monkeypatch.setattr(off, "td_target", spy)
    off.update(FixedBatchReplay(batch()), env_step=1000)
    assert torch.equal(seen[0], batch().reward)


@pytest.mark.parametrize("preset", ["ccfdm", "ccfdm_code"])
def test_key_encoder_gets_no_gradient_and_moves_only_by_ema(preset, monkeypatch, batch):
    agent = make(preset)
    replay = FixedBatchReplay(batch())
    agent.num_updates = 1  # next update is #2: no EMA step
    target_before = copy.deepcopy(agent.critic_target.state_dict())
    agent.update(replay, env_step=0)
    for k, v in agent.critic_target.state_dict().items():
        assert torch.equal(v, target_before[k]), k
    assert all(p.grad is None for p in agent.critic_target.parameters())

    snapshot = {}
    real = agent.update_target

    def spy():
        snapshot["online"] = copy.deepcopy(agent.critic.encoder.state_dict())
        snapshot["target"] = copy.deepcopy(agent.critic_target.encoder.state_dict())
        real()

    monkeypatch.setattr(agent, "update_target", spy)
    agent.update(replay, env_step=0)  # update #3: EMA step
    tau = agent.encoder_tau
    for k, v in agent.critic_target.encoder.state_dict().items():
        if v.is_floating_point():
            assert torch.allclose(v, (1 - tau) * snapshot["target"][k] + tau * snapshot["online"][k], atol=1e-6), k


@pytest.mark.parametrize("preset", ["ccfdm", "ccfdm_code"])
def test_actor_never_changes_the_conv(preset, batch):
    agent = make(preset)
    for opt in [agent.critic_opt, *agent.aux_opts]:  # frozen critic and FDM: any conv change would be the actor's
        for group in opt.param_groups:
            group["lr"] = 0.0
    conv = copy.deepcopy(agent.critic.encoder.trunk.state_dict())
    actor = copy.deepcopy(agent.actor.state_dict())
    metrics = agent.update(FixedBatchReplay(batch()), env_step=0)
    assert "actor_loss" in metrics
    for k, v in agent.critic.encoder.trunk.state_dict().items():
        assert torch.equal(v, conv[k])
    assert any(not torch.equal(v, actor[k]) for k, v in agent.actor.state_dict().items())


def test_similarity_and_fdm_switches(batch):
    assert make("ccfdm", similarity="dot").W is None
    from ccfdm.harness.method_labels import ablation_overrides

    agent = make("ccfdm", *ablation_overrides("no_fdm"))
    assert agent.dynamics is None and "dynamics" not in agent.modules(), "no FDM: no h and g at all"
    metrics = agent.update(FixedBatchReplay(batch()), env_step=0)
    assert "aux_loss" in metrics and "intrinsic_reward" not in metrics
    with pytest.raises(ValueError, match="agent.similarity"):
        from ccfdm.harness.validation import validate

        validate(compose(["agent=ccfdm", "agent.similarity=cosine"]))


def with_sgd(agent, lr=1e-2):
    """Every optimizer of `agent` as plain SGD over the same parameters.

    Adam's first steps are lr * g / (|g| + eps): for the many near-zero gradients of a fresh network
    (dead ReLU units, the 39,200 inputs of the heads) a float-noise difference between two equal
    computations (oneDNN picks kernels by buffer alignment) becomes a full lr-sized step. SGD keeps a
    difference of the computations at its own size, so equality of the updates is what is compared."""
    for name in ("actor_opt", "critic_opt", "alpha_opt"):
        setattr(agent, name, torch.optim.SGD(getattr(agent, name).param_groups[0]["params"], lr=lr))
    agent.aux_opts = [torch.optim.SGD(o.param_groups[0]["params"], lr=lr) for o in agent.aux_opts]
    return agent


def assert_same_parameters(agent, ref, atol=1e-5):
    for name, module in agent.modules().items():
        other = ref.modules()[name].state_dict()
        for k, v in module.state_dict().items():
            assert torch.allclose(v, other[k], atol=atol, rtol=0), f"{name}.{k}: {(v - other[k]).abs().max()}"
    if getattr(agent, "W", None) is not None:
        assert torch.allclose(agent.W, ref.W, atol=atol)
    assert torch.allclose(agent.log_alpha, ref.log_alpha, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_optimised_ccfdm_code_update_equals_the_official_order_reference(seed, batch):
    agent = with_sgd(make("ccfdm_code"))
    ref = copy.deepcopy(agent)
    for i in range(4):
        b, env_step = batch(seed=10 + i), 5000 * i
        # one seed for both: equal crops and policy noise only if both draw them in the official code's order
        torch.manual_seed(100 * seed + i)
        agent.update(FixedBatchReplay(b), env_step)
        torch.manual_seed(100 * seed + i)
        reference_update(ref, b, env_step)
    assert_same_parameters(agent, ref)
    assert float(agent.max_error) == pytest.approx(float(ref.max_error), rel=1e-6)
    # and the comparison is not vacuous: the parameters did move
    assert not torch.allclose(agent.W, make("ccfdm_code").W, atol=1e-3)


def test_ccfdm_code_keeps_torch_default_init_for_h_and_g_and_the_paper_preset_orthogonal():
    """The official code never applies weight_init to the module holding the action embedding and
    the predictor: PyTorch's Linear init (uniform within 1/sqrt(fan_in), non-zero biases)."""
    for preset, default in (("ccfdm_code", True), ("ccfdm", False)):
        linears = [m for m in make(preset).dynamics.modules() if isinstance(m, torch.nn.Linear)]
        assert linears
        for m in linears:
            w, bound = m.weight.detach(), 1 / math.sqrt(m.in_features)
            if default:
                assert torch.count_nonzero(m.bias) == m.bias.numel()
                assert w.abs().max() <= bound and m.bias.abs().max() <= bound
                assert not torch.allclose(w @ w.T, torch.eye(w.shape[0]), atol=0.1)
            else:
                assert torch.count_nonzero(m.bias) == 0
                small = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
                assert torch.allclose(small, torch.eye(small.shape[0]), atol=1e-4)


def test_paper_preset_takes_curls_cheetah_learning_rate_and_the_code_preset_its_script():
    for task, lr in (("cheetah_run", 2e-4), ("walker_walk", 1e-3)):
        a = compose(["agent=ccfdm", f"task={task}"]).agent
        assert (a.actor_lr, a.critic_lr) == (pytest.approx(lr), pytest.approx(lr))
    a = compose(["agent=ccfdm_code", "task=cheetah_run"]).agent
    assert (a.actor_lr, a.critic_lr) == (pytest.approx(1e-3), pytest.approx(1e-3))


def step_order(agent, batch, n=2):
    """Each of n updates as its backward-and-step calls (`_step`) and target EMAs, in order: a step is named by the
    optimizers it steps ("critic+aux": one backward of both losses)."""
    names = {id(agent.critic_opt): "critic", id(agent.actor_opt): "actor", id(agent.alpha_opt): "alpha",
             **{id(opt): "aux" for opt in agent.aux_opts}}
    calls = []
    real_step, real_target = agent._step, agent.update_target

    def step(loss, optimizers):
        calls.append("+".join(dict.fromkeys(names[id(opt)] for opt in optimizers)))
        return real_step(loss, optimizers)

    def target():
        calls.append("target")
        return real_target()

    agent._step, agent.update_target = step, target
    orders = []
    for _ in range(n):
        calls.clear()
        agent.update(FixedBatchReplay(batch()), env_step=0)
        orders.append(list(calls))
    return orders


@pytest.mark.parametrize("schedule, first, second", [
    ("code", ["critic", "actor", "alpha", "target", "aux"], ["critic", "aux"]),
    ("aux_first", ["aux", "critic", "actor", "alpha", "target"], ["aux", "critic"]),
    ("merged", ["critic+aux", "actor", "alpha", "target"], ["critic+aux"]),
])
def test_each_schedule_runs_its_plain_sequence(schedule, first, second, batch):
    over = {"update_schedule": schedule, "aux_update_every": 1}
    if schedule == "merged":
        over["double_encoder_step"] = False
    orders = step_order(make("ccfdm_code", **over), batch)
    assert orders == [first, second], "update 1 runs every step, update 2 skips the every-2nd actor and target"


def test_schedules_cost_their_stated_conv_passes(batch):
    from ccfdm.harness.measure import PassCounter

    def passes(preset, **over):
        agent = make(preset, **over)
        counter = PassCounter(agent)
        agent.update(FixedBatchReplay(batch()), 0)
        agent.update(FixedBatchReplay(batch()), 0)
        counter.close()
        return counter.forwards / 2, counter.backwards / 2

    assert passes("ccfdm") == (4.5, 2)  # aux_first: aux, then a new pass for the critic
    assert passes("ccfdm", update_schedule="merged") == (3, 1)  # one conv of obs for critic, InfoNCE and actor
    assert passes("ccfdm_code") == (5.5, 1.5)


@pytest.mark.parametrize("preset", ["ccfdm", "ccfdm_code"])
def test_curiosity_without_an_fdm_is_refused_and_the_no_fdm_ablation_drops_both(preset):
    from ccfdm.harness.method_labels import ablation_overrides
    from ccfdm.harness.validation import validate

    with pytest.raises(ValueError, match=r"^agent\.curiosity: needs agent\.fdm=true"):
        validate(compose([f"agent={preset}", "agent.fdm=false"]))
    cfg = compose([f"agent={preset}", *ablation_overrides("no_fdm")])
    validate(cfg)
    assert not cfg.agent.fdm and not cfg.agent.curiosity


def test_paper_preset_runs_algorithm_1s_order_and_merged_is_an_ablation():
    from ccfdm.harness.method_labels import ablation_overrides

    assert compose(["agent=ccfdm"]).agent.update_schedule == "aux_first"
    assert compose(["agent=ccfdm", *ablation_overrides("schedule_merged")]).agent.update_schedule == "merged"
    assert compose(["agent=ccfdm_code"]).agent.update_schedule == "code"


def test_double_encoder_step_needs_a_sequential_schedule():
    from ccfdm.harness.validation import validate

    with pytest.raises(ValueError, match="agent.double_encoder_step"):
        validate(compose(["agent=ccfdm_code", "agent.update_schedule=merged"]))
    with pytest.raises(ValueError, match="agent.update_schedule"):
        validate(compose(["agent=ccfdm", "agent.update_schedule=simultaneous"]))
