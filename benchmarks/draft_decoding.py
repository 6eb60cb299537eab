"""Free decoding with drafts from the episode's previous chain (infer.greedy) against one
model step a token, on a trained checkpoint's own closed-loop calls.

    python benchmarks/draft_decoding.py --policy CKPT [--suites id-direct] [--trials 1] [--threads 1] [--json OUT]
    python benchmarks/draft_decoding.py --oracle DATASET [--every 8] [--lm-layers 8] [--threads 1] [--json OUT]

--policy: rolls eval's first trials of each task out with the policy (drafting, as eval
runs it), keeps every call's observation, then decodes each episode's calls again both
ways, one after the other per call: prints how many chains come out the same, the passes
per chain and the decode seconds per call of each. Meant for a free-decoding checkpoint (ecot).

--oracle: no trained model; a model that writes DATASET's annotated ECoT chains exactly,
called every `--every` frames of each episode, decoded by infer.greedy with and without
the previous call's chain as the draft -> passes per chain and how many tokens each pass
feeds; the seconds of a T-token pass are measured on the small preset's LM (random-init
ECoT checkpoint, a real prefill first), so the decode time per call is an estimate.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from intentionvla.infer.greedy import DRAFT_TOKENS


class _Recording:
    """A policy that keeps each episode's observations (image, instruction, state)."""

    def __init__(self, policy) -> None:
        self.policy, self.camera, self.episodes = policy, policy.camera, []

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)
        self.episodes.append([])

    def infer(self, observation):
        self.episodes[-1].append((np.array(observation["image"]), observation["instruction"],
                                  np.array(observation["state"], dtype=np.float32)))
        return self.policy.infer(observation)


def record_calls(policy_path: str, suites: list[str], trials: int, seed: int):
    """The eval plan's first `trials` per task rolled out (the checkpoint's steps per chunk, as
    eval executes it) -> (engine, episodes of observations)."""
    from intentionvla.eval.policy import checkpoint_steps_per_chunk
    from intentionvla.eval.runner import RolloutSettings, make_env, parse_suites, plan_trials, run_trial
    from intentionvla.infer.policy import CheckpointPolicy

    policy = _Recording(CheckpointPolicy.from_checkpoint(policy_path))
    settings = RolloutSettings(steps_per_chunk=checkpoint_steps_per_chunk(policy_path))
    env = make_env({"cameras": (policy.camera,)})
    try:
        for spec in plan_trials(parse_suites(suites), trials, seed):
            run_trial(policy, env, spec, settings)
    finally:
        env.close()
    return policy.policy.engine, policy.episodes


def compare(engine, episodes) -> dict:
    """Each call decoded without and with the previous call's chain as the draft."""
    rows = []
    for calls in episodes:
        previous: list[int] = []
        for image, instruction, state in calls:
            plain = engine.infer(image, instruction, state, seed=0)
            drafted = engine.infer(image, instruction, state, seed=0, draft=previous)
            previous = drafted.reasoning_ids
            rows.append({"tokens": len(plain.reasoning_ids), "same": plain.reasoning_ids == drafted.reasoning_ids,
                         "passes_plain": plain.decode_steps, "passes_drafted": drafted.decode_steps,
                         "decode_s_plain": plain.timing["decode_s"], "decode_s_drafted": drafted.timing["decode_s"]})
    if not rows:
        raise SystemExit("no policy calls were recorded")

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    return {"calls": len(rows), "episodes": len(episodes), "same_chains": sum(r["same"] for r in rows),
            "tokens_per_chain": mean("tokens"), "passes_plain": mean("passes_plain"),
            "passes_drafted": mean("passes_drafted"), "decode_s_plain": mean("decode_s_plain"),
            "decode_s_drafted": mean("decode_s_drafted"),
            "decode_speedup": mean("decode_s_plain") / max(mean("decode_s_drafted"), 1e-9)}


class _Teacher:
    """Logits of one known chain over `vocab` (K,) token ids: at cache position p the next
    token is chain[p] (then the end token)."""

    def __init__(self, chain: list[int], end_id: int, vocab: torch.Tensor) -> None:
        self.row = {int(t): i for i, t in enumerate(vocab.tolist())}  # token id -> its logit's index
        self.chain, self.size = [self.row[t] for t in chain + [end_id]], len(vocab)
        self.position, self.passes = 0, []

    def _logits(self, indices: list[int]) -> torch.Tensor:
        return torch.nn.functional.one_hot(torch.tensor(indices), self.size).float()  # (T, K)

    def first(self) -> torch.Tensor:
        return self._logits(self.chain[:1])[0]  # (K,)

    def score(self, tokens: list[int]) -> torch.Tensor:
        start, self.position = self.position, self.position + len(tokens)
        self.passes.append(len(tokens))
        return self._logits([self.chain[min(start + i + 1, len(self.chain) - 1)] for i in range(len(tokens))])

    def rewind(self, n: int) -> None:
        self.position -= n


def small_ecot(lm_layers: int):
    """A random-init ECoT policy on the small preset (its LM's first `lm_layers` layers)."""
    from intentionvla.model import BackboneConfig, SmallBackboneSpec, build_tiny_policy

    return build_tiny_policy("ecot", seed=0, backbone=BackboneConfig(preset="small", small=SmallBackboneSpec(lm_layers=lm_layers)))


def pass_seconds(policy, lengths: list[int], repeats: int = 5) -> dict[int, float]:
    """Median seconds of one T-token decode pass (a 300-token reasoning vocabulary's head,
    about the chains' 266) after a prefill of a blank 224 px image and an instruction."""
    from intentionvla.model.inputs import encode_prompt

    vocab = torch.arange(300, device=policy.device)
    prompt = encode_prompt(policy.processor, np.zeros((224, 224, 3), np.uint8), policy.user_text("give me the phone"))
    out = {}
    with torch.inference_mode():
        ctx, _ = policy.prefill(prompt, [])
        policy.score(ctx, [1] * 60, vocab)  # a chain's worth of cache, as mid-decode
        for t in lengths:
            times = []
            for _ in range(repeats + 1):
                t0 = time.perf_counter()
                policy.score(ctx, [1] * t, vocab)
                times.append(time.perf_counter() - t0)
                ctx.rewind(t)
            out[t] = float(np.median(times[1:]))
    return out


def oracle(dataset: Path, every: int, lm_layers: int, draft_tokens: int = DRAFT_TOKENS) -> dict:
    """Passes per chain with and without drafts if the model wrote the annotated chains."""
    from intentionvla.annotate.formats import reasoning_for
    from intentionvla.infer.greedy import greedy_decode
    from intentionvla.model.tokenizer import IM_END

    policy = small_ecot(lm_layers)
    tok = policy.tokenizer
    end_id = tok.convert_tokens_to_ids(IM_END)
    chains: dict[int, list[list[int]]] = {}
    for (episode, frame), text in sorted(reasoning_for(dataset, "ecot").items()):
        if frame % every == 0:
            chains.setdefault(episode, []).append(tok(text, add_special_tokens=False)["input_ids"])
    vocab = torch.tensor(sorted({t for calls in chains.values() for c in calls for t in c} | {end_id}))  # (K,)
    plain, drafted = [], []
    for calls in chains.values():
        previous: list[int] = []
        for chain in calls:
            for source, passes in (([], plain), (previous, drafted)):
                teacher = _Teacher(chain, end_id, vocab)
                out = greedy_decode(teacher.first(), teacher.score, teacher.rewind, {end_id},
                                    policy.config.reasoning_budget, vocab, source, draft_tokens)
                if out.ids != chain:
                    raise RuntimeError(f"the decode left the annotated chain: {out.ids} vs {chain}")
                passes.append(teacher.passes)
            previous = chain
    lengths = sorted({n for p in plain + drafted for n in p})
    seconds = pass_seconds(policy, lengths)

    def summary(runs: list[list[int]]) -> dict:
        return {"passes_per_chain": float(np.mean([len(r) for r in runs])),
                "tokens_per_pass": float(np.mean([n for r in runs for n in r])),
                "decode_s_per_call": float(np.mean([sum(seconds[n] for n in r) for r in runs]))}

    result = {"dataset": str(dataset), "every": every, "lm_layers": lm_layers, "calls": len(plain),
              "episodes": len(chains), "tokens_per_chain": float(np.mean([sum(r) for r in plain])),
              "plain": summary(plain), "drafted": summary(drafted),
              "pass_seconds": {str(k): v for k, v in seconds.items()}}
    result["decode_speedup"] = result["plain"]["decode_s_per_call"] / result["drafted"]["decode_s_per_call"]
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--policy", help="a trained checkpoint folder that decodes freely (ecot)")
    mode.add_argument("--oracle", type=Path, metavar="DATASET", help="an annotated dataset: its ECoT chains as the model's")
    parser.add_argument("--every", type=int, default=8, help="--oracle: frames between calls (steps per chunk)")
    parser.add_argument("--lm-layers", type=int, default=8, help="--oracle: the small preset LM's first N layers")
    parser.add_argument("--suites", default="id-direct", help="comma-separated eval suites")
    parser.add_argument("--trials", type=int, default=1, help="trials per task (eval's plan, its first ones)")
    parser.add_argument("--seed", type=int, default=0, help="eval's plan seed")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", type=Path, default=None, help="write the summary here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.oracle:
        summary = {"threads": args.threads, **oracle(args.oracle, args.every, args.lm_layers)}
    else:
        engine, episodes = record_calls(args.policy, args.suites.split(","), args.trials, args.seed)
        summary = {"policy": args.policy, "suites": args.suites, "trials": args.trials, "threads": args.threads,
                   **compare(engine, episodes)}
    print(json.dumps(summary, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
