"""Does the pretrained LM's state name the task of an instruction it never saw?

The object_poses head names the objects from the VLM's prompt state; on unseen wording
(the unseen-instruction suite) that choice is what fails first (docs/results.md, section
10). This measures it on text alone, before any training: SmolLM2-135M-Instruct from its
wheel reads each in-distribution task's direct and intention instructions (sim/tasks.yaml)
in the chat format, a linear classifier (and nearest centroid, cosine) of its final-layer
states learns the task, and is scored on the tasks' unseen instructions.

    python benchmarks/instruction_probe.py [--layers 8,30] [--json OUT]

Per number of kept decoder layers and pooling ("last": the prompt's last token; "mean": the
mean over the prompt's tokens, what the pose head's classifier reads): accuracy on
the unseen instructions (chance 1/6).
"""
from __future__ import annotations

import argparse
import json

import torch
from torch.nn import functional as F

from intentionvla.model.composite import pretrained_lm_and_tokenizer
from intentionvla.model.processor import format_user_turn
from intentionvla.model.tokenizer import IMAGE_PAD, VISION_END, VISION_START
from intentionvla.sim.tasks import get_suite, get_task, suite_tasks


def instructions() -> tuple[list[tuple[int, str]], list[tuple[int, str]], list[str]]:
    """(train: direct + intention, test: unseen) as (task index, text), and the task names."""
    names = sorted(suite_tasks("id-direct"))
    train, test = [], []
    for k, name in enumerate(names):
        task = get_task(name)
        train += [(k, s) for s in (task.direct, *task.intention)]
        test += [(k, s) for s in task.unseen]
    return train, test, names


@torch.no_grad()
def states(lm, tokenizer, texts: list[str], layer: int) -> dict[str, torch.Tensor]:
    """Texts -> {"last": (T, D), "mean": (T, D)} hidden states after `layer` decoder layers
    (the final norm is applied only to the full stack's output)."""
    last, mean = [], []
    for text in texts:
        chat = format_user_turn(text).replace(VISION_START + IMAGE_PAD + VISION_END, "")  # text only
        ids = tokenizer(chat, return_tensors="pt", add_special_tokens=False)["input_ids"]
        hidden = lm.model(input_ids=ids, output_hidden_states=True).hidden_states[layer][0]  # (L, D)
        last.append(hidden[-1])
        mean.append(hidden.mean(0))
    return {"last": torch.stack(last), "mean": torch.stack(mean)}


def scores(train: torch.Tensor, y_train: torch.Tensor, test: torch.Tensor, y_test: torch.Tensor,
           classes: int, steps: int = 300) -> dict[str, float]:
    """Standardized features -> accuracy of nearest centroid (cosine) and of a linear classifier."""
    mu, sd = train.mean(0), train.std(0) + 1e-4
    train, test = (train - mu) / sd, (test - mu) / sd
    centroids = torch.stack([train[y_train == k].mean(0) for k in range(classes)])
    nearest = (F.normalize(test, dim=-1) @ F.normalize(centroids, dim=-1).T).argmax(-1)
    torch.manual_seed(0)
    linear = torch.nn.Linear(train.shape[1], classes)
    opt = torch.optim.Adam(linear.parameters(), 1e-2, weight_decay=1e-3)
    for _ in range(steps):
        loss = F.cross_entropy(linear(train), y_train)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        predicted = linear(test).argmax(-1)
    return {"nearest_centroid": float((nearest == y_test).float().mean()),
            "linear": float((predicted == y_test).float().mean())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layers", default="8,30", help="kept decoder layers to probe, comma separated")
    parser.add_argument("--json", help="also write the numbers here")
    args = parser.parse_args(argv)
    torch.set_num_threads(2)
    get_suite("unseen-instruction")  # a clear error if the suite is missing
    train, test, names = instructions()
    lm, tokenizer = pretrained_lm_and_tokenizer()
    y_train = torch.tensor([k for k, _ in train])
    y_test = torch.tensor([k for k, _ in test])
    results = {"train_instructions": len(train), "test_instructions": len(test), "tasks": names, "probes": {}}
    for layer in (int(v) for v in args.layers.split(",")):
        a, b = states(lm, tokenizer, [s for _, s in train], layer), states(lm, tokenizer, [s for _, s in test], layer)
        for pooling in ("last", "mean"):
            row = scores(a[pooling], y_train, b[pooling], y_test, len(names))
            results["probes"][f"{layer}-{pooling}"] = row
            print(f"layers {layer:2d}, {pooling:4s}: unseen-instruction task accuracy  nearest centroid "
                  f"{row['nearest_centroid']:.2f}  linear {row['linear']:.2f}  "
                  f"({len(train)} train / {len(test)} unseen instructions, chance {1 / len(names):.2f})", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
