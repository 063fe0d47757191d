"""The fast training path (docs/decisions/0025-fast-training.md) computes what the plain one did."""

import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from octo_fixtures import TASKS, bowl_stats, make_config, raw_training_batch


def build(**overrides):
    from lerobot_policy_octo import OctoPolicy, make_octo_pre_post_processors

    torch.manual_seed(0)
    config = make_config(**overrides)
    preprocessor, _ = make_octo_pre_post_processors(config, bowl_stats())
    return OctoPolicy(config), preprocessor


def one_pass(block, x: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """The block as one masked pass over the whole sequence (the plain path before 0025)."""
    batch, length, dim = x.shape
    q, k, v = block.qkv(block.norm_attn(x)).view(batch, length, 3, block.n_heads, -1).permute(2, 0, 3, 1, 4)
    attended = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed[:, None])
    x = x + block.out(attended.transpose(1, 2).reshape(batch, length, dim))
    return x + block.mlp(block.norm_mlp(x))


def test_shared_task_stream_equals_one_pass_over_each_sample():
    from lerobot_policy_octo.modeling_octo import TransformerBlock, block_causal_attention_rules

    torch.manual_seed(0)
    n_task, n_obs, steps, dim = 5, 3, 2, 16
    block = TransformerBlock(dim, n_heads=2, dim_feedforward=32, dropout=0.0).eval()
    rules = block_causal_attention_rules(n_task, n_obs, steps)
    instruction = torch.tensor([1, 0, 1, 1])  # four samples, two distinct instructions
    task_mask = torch.tensor([[True] * 5, [True] * 3 + [False] * 2])
    step_valid = torch.tensor([[True, True], [False, True], [True, True], [False, True]])
    task = torch.randn(2, n_task, dim)
    obs = torch.randn(4, steps * (n_obs + 1), dim)
    key_valid = torch.cat([task_mask[instruction], step_valid.repeat_interleave(n_obs + 1, dim=1)], dim=1)
    allowed = rules[None] & key_valid[:, None, :]

    new_task, new_obs = block(task, obs, instruction, rules[None, :n_task, :n_task] & task_mask[:, None],
                              allowed[:, n_task:])
    reference = one_pass(block, torch.cat([task[instruction], obs], dim=1), allowed)
    torch.testing.assert_close(new_task[instruction], reference[:, :n_task])
    torch.testing.assert_close(new_obs, reference[:, n_task:])


def test_batched_readouts_equal_each_sample_encoded_alone():
    policy, pre = build(n_obs_steps=2)
    policy.eval()
    raw = raw_training_batch(policy.config, batch_size=6)
    raw["task"] = [TASKS[0], TASKS[1], TASKS[0], TASKS[2], TASKS[0], TASKS[1]]
    batch = pre(raw)
    step_valid = ~batch["observation.images.wrist_is_pad"]
    together = policy.model.encode(batch, step_valid)
    for i in range(6):
        alone = policy.model.encode({k: v[i : i + 1] if torch.is_tensor(v) else v for k, v in batch.items()},
                                    step_valid[i : i + 1])
        for group in ("task", "obs", "readout"):
            torch.testing.assert_close(together[group][i : i + 1], alone[group], atol=1e-5, rtol=1e-5)


def test_fused_optimizer_steps_as_the_plain_one():
    policy, pre = build()
    assert policy.config.get_optimizer_preset().fused  # the fast path is the default
    batch = pre(raw_training_batch(policy.config, batch_size=4))
    plain, _ = build()
    plain.load_state_dict(policy.state_dict())
    optimizers = [policy.config.get_optimizer_preset().build(policy.parameters()),
                  torch.optim.AdamW(plain.parameters(), lr=policy.config.optimizer_lr,
                                    weight_decay=policy.config.optimizer_weight_decay)]
    gradients = {}
    for model, optimizer in zip((policy, plain), optimizers, strict=True):
        model.eval()  # no augmentation; the head's draws come from the seed
        for _ in range(2):
            torch.manual_seed(1)
            model.forward(batch)[0].backward()
            gradients = {name: p.grad.abs() for name, p in model.named_parameters()}
            optimizer.step()
            optimizer.zero_grad()
    for (name, fused), plain_param in zip(policy.named_parameters(), plain.parameters(), strict=True):
        # Adam turns a rounding-level gradient (the attention keys' bias gets none in exact arithmetic)
        # into a full-size step of either sign: only entries with a real gradient are comparable.
        real = gradients[name] > 1e-6
        assert real.float().mean() > 0.5, name
        torch.testing.assert_close(fused[real], plain_param[real], atol=1e-6, rtol=1e-5, msg=name)


def test_more_noise_draws_lower_the_loss_variance():
    losses = {}
    for draws in (1, 4):
        policy, pre = build(diffusion_noise_samples=draws)
        policy.eval()
        batch = pre(raw_training_batch(policy.config, batch_size=4))
        with torch.no_grad():
            losses[draws] = torch.stack([torch.manual_seed(seed) and policy.forward(batch)[0] for seed in range(40)])
    assert losses[4].var() < 0.6 * losses[1].var()
    assert losses[4].mean() == pytest.approx(losses[1].mean().item(), rel=0.25)


def test_building_the_policy_sets_its_thread_count():
    previous = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        build()
        assert torch.get_num_threads() == 1
        torch.set_num_threads(2)
        build(num_threads=None)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(previous)
