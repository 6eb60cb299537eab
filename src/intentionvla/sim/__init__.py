"""IntentionSim: the IntentionVLA paper's WidowX-250s tabletop protocol in MuJoCo.

Submodules are imported on demand (mujoco and rendering are not loaded by this package):
`env.IntentionSimEnv`, `expert.run_expert_episode`, `tasks.get_suite`, ...
"""
