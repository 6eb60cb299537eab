"""`intentionvla eval`'s run config: the flags are its fields (core.run_config)."""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any


@dataclass
class EvalConfig:
    """Roll a policy out in the simulator; write success rates per suite and task."""

    policy: str  # checkpoint folder, 'expert' (the scripted expert, an upper bound), or a policy server's ws://HOST:PORT (key: $INTENTIONVLA_API_KEY)
    suite: str  # suite name(s), comma separated (e.g. id-direct,id-intention)
    trials: int  # rollouts per task
    json: str  # results file to write (an interrupted run resumes from <json>.partial.jsonl)
    seed: int = 0  # base seed; each trial's seed derives from it
    workers: int = 1  # parallel rollout processes
    instructions: str | None = None  # YAML/JSON instruction file replacing the suite's instructions
    video_dir: str | None = None  # write one mp4 per rollout here
    steps_per_chunk: int | None = None  # actions executed per policy call (None: the checkpoint's or server's recommendation, else the whole chunk; 1 with ensembling)
    temporal_ensemble: bool = False  # average overlapping chunks with exponential weights (ACT)
    ensemble_decay: float = 0.01  # weight decay of temporal ensembling
    refresh_every: int | None = None  # fresh reasoning every K control steps, the last reused in between (None: every chunk)
    given_reasoning: str | None = None  # condition every call on this reasoning text, nothing decoded ("": none)
    max_steps: int | None = None  # step limit per rollout (None, and at most: the task's time limit)
    intervene_object: str | None = None  # "distractor": at every call the object the decoded reasoning names is swapped for a distractor in the scene; results gain followed_rate (the share of rollouts whose first grasp is that distractor)
    label: str | None = None  # the model's name in reports (None: its policy type)
    ablation: str | None = None  # report tags, comma separated: full, no-intention, no-spatial, no-compact, vlm-and-expert, expert-only
    progress: bool = True  # a progress bar
    objects: str | None = None  # YAML objects file merged over sim/objects.yaml (new objects, or new looks of existing ones)
    tasks: str | None = None  # YAML tasks file merged over sim/tasks.yaml (new tasks and suites, or changed ones)
    randomize: str | None = None  # scene variation drawn per trial from its seed, comma separated: lighting,texture,camera

    def validate(self) -> None:
        for name in ("trials", "workers", "steps_per_chunk", "refresh_every", "max_steps"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {value}")

    def evaluate_kwargs(self) -> dict[str, Any]:
        """eval.runner.evaluate's keyword arguments: every field but the positional three and the output."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("policy", "suite", "trials", "json")}
