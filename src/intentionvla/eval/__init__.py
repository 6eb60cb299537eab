"""Closed-loop evaluation in the simulator and the paper-style report.

- `runner.evaluate(policy, suites, trials, ...)`: rollouts -> results dict (schema in results.py)
- `policy`: the `Policy` interface, `EnginePolicy` (a checkpoint), `ExpertPolicy` (scripted expert)
- `execution.ActionScheduler`: steps per chunk and temporal ensembling
- `report.build_report(paths, out_dir)`: Markdown + CSV tables and the unseen-instruction chart
"""
from intentionvla.eval.policy import ActionChunk, EnginePolicy, ExpertPolicy, Policy
from intentionvla.eval.report import build_report
from intentionvla.eval.runner import evaluate

__all__ = ["ActionChunk", "EnginePolicy", "ExpertPolicy", "Policy", "build_report", "evaluate"]
