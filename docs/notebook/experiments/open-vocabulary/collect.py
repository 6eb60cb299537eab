"""Expert rollouts on grounding tasks (receptacles of other looks), in-distribution tasks and
the novel tasks; every 4th step: frame -> pose maps, state, true poses, the pair's names."""
import sys, numpy as np, torch
from safetensors.torch import save_file
from intentionvla.sim import tasks as T
from intentionvla.sim.objects import load_catalog, get_object
from intentionvla.sim.expert import ScriptedExpert
from intentionvla.eval.runner import make_env
from intentionvla.model import load_policy
torch.set_num_threads(2)
kind, n_eps, seed0, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
registry, _ = T._registry()
cat = load_catalog()
MOVABLE = ["phone", "glue_stick", "marker", "rag", "pencil_box"]
GROUND = [n for n in cat if n.startswith(("plate_", "storage_box_", "pencil_box_big_", "mat_"))]
rng = np.random.default_rng(seed0)
def grounding_task(k):
    tgt = MOVABLE[rng.integers(len(MOVABLE))]; pl = GROUND[rng.integers(len(GROUND))]
    rel = "in" if get_object(pl).container else "on"
    pool = [m for m in MOVABLE if m != tgt] + ["charger", "hand"] + [g for g in GROUND if g != pl]
    d = tuple(rng.choice(pool, 3, replace=False))
    tid = f"ground_{k}"
    registry[tid] = T.Task(tid, "grounding", tgt, pl, rel, d, 180, f"Put the {tgt} {rel} the {pl}.", (), ())
    return tid
if kind == "ground":
    plan = [grounding_task(k) for k in range(n_eps)]
else:
    ids = T.suite_tasks(kind)
    plan = [ids[k % len(ids)] for k in range(n_eps)]
policy = load_policy("outputs/refine/full-perobject").policy
head = policy.object_poses
env = make_env({})
imgs, states, envs, names, ep, present = [], [], [], [], [], []
ALL = sorted({spec.description for spec in cat.values()})
succ = 0
for k, tid in enumerate(plan):
    try:
        obs, info = env.reset(seed=seed0 + k, options={"task": tid})
    except ValueError as exc:  # a layout that does not fit
        print("skip", tid, exc, flush=True); continue
    task = T.get_task(tid)
    ex = ScriptedExpert(); ex.reset(task, np.random.default_rng(seed0 + k))
    pair = (get_object(task.target).description, get_object(task.placement).description)
    for step in range(task.time_limit):
        if step % 4 == 0:
            cam = list(obs["images"])[0]
            imgs.append(obs["images"][cam]); states.append(np.asarray(obs["state"], np.float32))
            envs.append(np.asarray(info["environment_state"], np.float32)); names.append(pair); ep.append(k)
            present.append([ALL.index(get_object(o).description) for o in env.object_names])
        obs, _, term, trunc, info = env.step(ex.act(obs, info))
        if term or trunc:
            break
    succ += bool(info["success"])
    if k % 20 == 0: print(k, tid, pair, len(imgs), flush=True)
calib = env.calibration()[cam]
env.close()
maps = torch.cat([head.maps(np.stack(imgs[i:i + 64])).to(torch.float16) for i in range(0, len(imgs), 64)])
vocab = sorted({n for p in names for n in p})
idx = torch.tensor([[vocab.index(a), vocab.index(b)] for a, b in names])
save_file({"maps": maps, "raw_state": torch.from_numpy(np.stack(states)), "env_state": torch.from_numpy(np.stack(envs)),
           "names": idx, "episode": torch.tensor(ep), "present": torch.tensor(present)}, out,
          metadata={"vocab": "|".join(vocab), "all": "|".join(ALL), "camera": cam,
           "K": str(np.asarray(calib["K"]).tolist()), "R": str(np.asarray(calib["R"]).tolist()),
           "t": str(np.asarray(calib["t"]).tolist()), "width": str(calib["width"]), "height": str(calib["height"])})
print("episodes", len(plan), "successes", succ, "frames", len(imgs), "vocab", vocab)
