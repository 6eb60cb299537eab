"""Closed-loop evaluation in the simulator and the paper-style report.

- `runner.evaluate(policy, suites, trials, ...)`: rollouts -> results dict (schema in results.py)
- `policy`: what a policy spec names (a checkpoint, the scripted expert, a ws:// server, a factory)
- `remote.RemotePolicy`: a policy server behind the one policy interface (core.policy)
- `execution.ActionScheduler`: the one chunk executor (chunking, temporal ensembling, reasoning refresh)
- `rollout`: `sim rollout`, one episode through a policy server
- `report.build_report(paths, out_dir)`: Markdown + CSV tables and the unseen-instruction chart
"""
from intentionvla.core.lazy import lazy_exports

_EXPORTS = {"ExpertPolicy": "policy", "build_report": "report", "evaluate": "runner"}
__all__ = list(_EXPORTS)
__getattr__ = lazy_exports(__name__, _EXPORTS)  # the console script imports eval.cli without the model stack
