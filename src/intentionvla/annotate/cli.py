"""`intentionvla annotate DATASET ...`: annotate a LeRobot v3.0 dataset in place."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from intentionvla.core.schema import CAMERA


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "annotate", help="write the embodied intention reasoning sidecar of a dataset",
        description="Annotate DATASET (LeRobot v3.0 with camera calibration) into "
        "DATASET/annotations/reasoning.parquet. Resumes an interrupted run.")
    p.add_argument("dataset", type=Path)
    p.add_argument("--reasoner", choices=("template", "openai"), default="template")
    p.add_argument("--base-url", default=None, help="OpenAI-compatible endpoint (default: OpenAI)")
    p.add_argument("--model", default=None, help="chat model name, e.g. gpt-4o")
    p.add_argument("--api-key-env", default="OPENAI_API_KEY", help="environment variable holding the key")
    p.add_argument("--prompt-version", default="intention_v1")
    p.add_argument("--rate-limit", type=float, default=None, help="max requests per second")
    p.add_argument("--max-in-flight", type=int, default=4, help="max concurrent reasoner requests")
    p.add_argument("--detector", choices=("sim", "florence2"), default="sim")
    p.add_argument("--detector-path", default=None, help="local Florence-2 directory")
    p.add_argument("--detector-device", default="cpu")
    p.add_argument("--camera", default=CAMERA)
    p.add_argument("--workers", type=int, default=4)
    p.add_argument("--horizon", type=int, default=5, help="frames ahead for the compact direction")
    p.add_argument("--dead-zone", type=float, default=0.01, help="metres of motion ignored")
    p.add_argument("--json", type=Path, default=None, help="write the summary here")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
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
                                  dead_zone=args.dead_zone, progress=not args.no_progress)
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
    parser = argparse.ArgumentParser(prog="intentionvla")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["annotate", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
