"""Shared pieces of the model / inference tests: the tokenizer corpus of tiny random
policies and a short overfitting loop (so a test can teach a tiny VLM one reasoning)."""
import torch

TEXTS = ["move left to phone", "move forward right to marker", "give me the phone",
         "the user wants the phone, so grasp it and hand it over"] * 5


def overfit_lm(policy, batch: dict, steps: int, lr: float = 3e-3) -> float:
    """Full-batch AdamW on the backbone's LM loss; returns the last loss."""
    opt = torch.optim.AdamW(policy.backbone.parameters(), lr=lr)
    policy.train()
    for _ in range(steps):
        loss = policy.lm_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    return loss.item()


def tiny_composite_backbone():
    """A BackboneConfig for a random composite backbone (no wheel): 64 px images, 2 x 2
    image tokens, a 2-layer Llama of width 64."""
    from intentionvla.model import BackboneConfig, SmallBackboneSpec

    return BackboneConfig(preset="small", small=SmallBackboneSpec(pretrained=False, image_size=64, image_grid=2))
