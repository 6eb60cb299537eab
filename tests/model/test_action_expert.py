"""The action expert owns its diffusion: DDIM schedule, loss and sampling."""
import pytest
import torch

from intentionvla.model.action_head import ActionExpert


def _expert(**kw):
    return ActionExpert(vlm_dim=16, num_queries=2, action_dim=7, chunk_size=4, width=32, connector_layers=1,
                        dit_layers=1, heads=2, mlp_ratio=2.0, dropout=0.0, **kw)


def test_ddim_sampling_starts_at_the_last_training_step():
    """diffusers' default "leading" spacing starts at t = 90 of 100 with 10 steps: the
    first DDIM step then never sees pure noise. "trailing" starts at 99."""
    expert = _expert(num_train_timesteps=100, num_inference_steps=10)
    expert.sample_scheduler.set_timesteps(10)
    steps = expert.sample_scheduler.timesteps.tolist()
    assert steps[0] == 99 and len(steps) == 10 and steps == sorted(steps, reverse=True)


def test_loss_and_sample_shapes_and_errors():
    expert = _expert()
    feats = torch.randn(3, 2, 16)
    loss = expert.loss(feats, torch.rand(3, 4, 7) * 2 - 1, n_noise_samples=2)
    assert loss.ndim == 0 and torch.isfinite(loss)
    out = expert.sample(feats, steps=3, generator=torch.Generator().manual_seed(0))
    assert out.shape == (3, 4, 7) and out.abs().max() <= 1 + 1e-6
    with pytest.raises(ValueError, match=r"\(B, H, A\)"):
        expert.loss(feats, torch.zeros(3, 5, 7))


def test_init_noise_zero_samples_one_chunk_per_condition():
    """ddim_init_noise 0: DDIM starts from the distribution's centre, so the chunk no longer
    depends on the noise seed; 1 (the default) samples."""
    from intentionvla.model.configuration_intentionvla import PolicyConfig

    feats = torch.randn(2, 2, 16)
    torch.manual_seed(0)
    sampled = _expert()
    torch.manual_seed(0)
    centred = _expert(init_noise=0.0)
    draws = [m.sample(feats, steps=3, generator=torch.Generator().manual_seed(s)) for m in (sampled, centred)
             for s in (0, 1)]
    assert not torch.allclose(draws[0], draws[1])
    torch.testing.assert_close(draws[2], draws[3])
    assert ActionExpert.from_config(PolicyConfig(ddim_init_noise=0.0), vlm_dim=16).init_noise == 0.0
    with pytest.raises(ValueError, match="ddim_init_noise"):
        PolicyConfig(ddim_init_noise=-1.0).validate()
