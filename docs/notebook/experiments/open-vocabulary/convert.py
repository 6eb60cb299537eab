"""The five-hands demonstrations (section 29's feature cache + labels) and its rollout frames
-> the experiment's frame files (names as catalog descriptions; scene = all seven ID objects)."""
import json, numpy as np, torch
from safetensors import safe_open
from safetensors.torch import save_file, load_file
from intentionvla.model import load_policy
from intentionvla.train.data import Stage2Dataset
from intentionvla.train.stage2 import object_pose_labels
from intentionvla.data.pose_frames import read_pose_frames
from intentionvla.sim.objects import load_catalog, get_object
S = "/work/scratch/openvocab"
cat = load_catalog()
with safe_open(f"{S}/novel.safetensors", "pt") as f: ALL = f.metadata()["all"].split("|")
loaded = load_policy("outputs/refine/full-perobject"); head, pcfg = loaded.policy.object_poses, loaded.policy.config
desc = [get_object(n.replace(" ", "_")).description for n in head.objects]
ID_SCENE = [ALL.index(d) for d in desc]
def write(out, maps, state, env, objects, calib):
    vocab = sorted(set(desc)); names = torch.tensor([[vocab.index(desc[a]), vocab.index(desc[b])] for a, b in objects.tolist()])
    save_file({"maps": maps.to(torch.float16).contiguous(), "raw_state": state.contiguous(), "env_state": env.contiguous(), "names": names,
               "episode": torch.zeros(len(names), dtype=torch.long), "present": torch.tensor([ID_SCENE] * len(names))}, out,
              metadata={"vocab": "|".join(vocab), "all": "|".join(ALL), **{k: str(np.asarray(calib[k]).tolist()) for k in ("K", "R", "t")},
                        "width": str(calib["width"]), "height": str(calib["height"]), "camera": "front"})
    print(out, len(names))
demos = Stage2Dataset.from_dataset("outputs/hands/dataset", pcfg.policy_type, pcfg.chunk_size, loaded.normalizer, pcfg.camera, pcfg.use_state, pcfg.action_space)
labels, calib = object_pose_labels(demos, head)
maps = load_file("outputs/refine/full-perobject/feature_cache/pose-maps.safetensors")["maps"]
write(f"{S}/demos.safetensors", maps, labels["raw_state"], labels["env_state"], labels["objects"], calib)
t, summary, c2 = read_pose_frames("outputs/refine/frames-id-seed1.safetensors")
write(f"{S}/rollouts.safetensors", t["maps"], t["raw_state"], t["env_state"], t["objects"], c2)
