"""`intentionvla annotate DATASET ...`: annotate a LeRobot v3.0 dataset in place."""
from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from intentionvla.core.run_config import add_command, parse
from intentionvla.core.schema import CAMERA

PROG = "intentionvla annotate"


@dataclass
class AnnotateConfig:
    """Annotate DATASET (LeRobot v3.0 with camera calibration) into
    DATASET/annotations/reasoning.parquet. Resumes an interrupted run."""

    dataset: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="DATASET")]  # the dataset to annotate, in place
    reasoner: Literal["template", "openai"] = "template"
    base_url: str | None = None  # OpenAI-compatible endpoint (None: OpenAI)
    model: str | None = None  # chat model name, e.g. gpt-4o
    api_key_env: str = "OPENAI_API_KEY"  # environment variable holding the key
    prompt_version: str = "intention_v1"
    rate_limit: float | None = None  # max requests per second
    max_in_flight: int = 4  # max concurrent reasoner requests
    detector: Literal["sim", "florence2"] = "sim"
    detector_path: str | None = None  # local Florence-2 directory
    detector_device: str = "cpu"
    camera: str = CAMERA
    workers: int = 4
    horizon: int = 5  # frames ahead for the compact direction
    dead_zone: float = 0.01  # metres of motion ignored
    json: Path | None = None  # write the summary here
    progress: bool = True  # a progress bar


def register(subparsers) -> None:
    add_command(subparsers, "annotate", "write the embodied intention reasoning sidecar of a dataset", run,
                AnnotateConfig)


def run(args: AnnotateConfig) -> int:
    from .spatial import make_detector
    from .intention import make_reasoner
    from .pipeline import AnnotationPipeline, open_dataset

    dataset = open_dataset(args.dataset)
    kwargs = {}
    if args.reasoner == "openai":
        key = os.environ.get(args.api_key_env)
        if not key and not args.base_url:
            raise ValueError(f"--reasoner openai: environment variable {args.api_key_env} is not set")
        kwargs = dict(base_url=args.base_url, model=args.model, api_key=key,
                      cache_path=args.dataset / "annotations" / "reasoner_cache.jsonl",
                      prompt_version=args.prompt_version, rate_limit=args.rate_limit,
                      max_in_flight=args.max_in_flight)
    reasoner = make_reasoner(args.reasoner, **kwargs)
    det_kwargs = {"device": args.detector_device} if args.detector == "florence2" else {}
    detector = make_detector(args.detector, args.detector_path, **det_kwargs)
    pipeline = AnnotationPipeline(args.dataset, dataset, reasoner, detector, camera=args.camera,
                                  workers=args.workers, horizon=args.horizon,
                                  dead_zone=args.dead_zone, progress=args.progress)
    result = pipeline.run()
    s = result.summary
    print(f"annotated {s['frames']} frames of {s['episodes']} episodes -> {result.sidecar}\n"
          f"  boxes interpolated {s['interpolated']}, end effector out of view {s['out_of_view']}, "
          f"reasoner calls {s['reasoner_calls']}, cache hits {s['cache_hits']}, "
          f"resumed {s['resumed']} module-episodes, {s['seconds']} s", file=sys.stderr)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(s, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m intentionvla.annotate.cli DATASET ...``: the same command without
    loading the other packages' CLIs."""
    return run(parse(AnnotateConfig, sys.argv[1:] if argv is None else argv, PROG))


if __name__ == "__main__":
    sys.exit(main())
