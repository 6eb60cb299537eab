"""Open-vocabulary naming on first frames: per slot, the catalog objects the localizer's
presence says are in the scene; among them the one closest (MiniLM) to the instruction."""
import sys, json, numpy as np, torch
sys.argv = [sys.argv[0], "novel", "0", sys.argv[1]]
exec(open("/work/scratch/openvocab/train_loc.py").read().split("data = [load(s)")[0])  # helpers only
from safetensors import safe_open
from intentionvla.sim.tasks import get_task, suite_tasks
from intentionvla.sim.objects import get_object
ck = torch.load(f"{S}/loc-{tag}.pt", weights_only=True, weights_only=True)
loc = ObjectLocalizer(784, 128, 768, fine_channels=FINE_MAP_CHANNELS, readout="per-object"); loc.load_state_dict(ck["loc"])
presence = torch.nn.Linear(1, 1); presence.load_state_dict(ck["presence"])
with safe_open(f"{S}/novel.safetensors", "pt") as f: ALL = f.metadata()["all"].split("|")
A = emb(ALL)
def run(name, suite, kinds):
    t, _ = load(name)
    ep = t["episode"].numpy(); first = [int(np.flatnonzero(ep == e)[0]) for e in np.unique(ep)]
    ids = suite_tasks(suite); rows = []
    for j, fi in enumerate(first):
        task = get_task(ids[int(ep[fi]) % len(ids)])
        truth = (get_object(task.target).description, get_object(task.placement).description)
        assert truth == t["pair"][fi], (truth, t["pair"][fi])
        maps = t["maps"][fi:fi+1].float().expand(len(ALL), -1, -1); st = t["raw_state"][fi:fi+1].expand(len(ALL), -1)
        with torch.no_grad():
            p = torch.sigmoid(presence(loc(maps, st, torch.cat([A, A], 1)).heat.amax(-1, keepdim=True)).squeeze(-1))  # (A, 2)
        scene = {ALL[i] for i in t["present"][fi].tolist()}
        for kind in kinds:
            for ins in task.instructions(kind):
                sim = (emb([ins]) @ A.T)[0]
                named = []
                for k in range(2):
                    cand = (p[:, k] > 0.5).nonzero().flatten().tolist() or list(range(len(ALL)))
                    named.append(ALL[max(cand, key=lambda c: sim[c])])
                rows.append(dict(task=task.task_id, ins=ins, right=tuple(named) == truth, named=named,
                                 present_found=sorted(ALL[i] for i in (p.max(1).values > 0.5).nonzero().flatten().tolist()),
                                 scene=sorted(scene)))
    acc = np.mean([r["right"] for r in rows])
    print(name, suite, f"{acc:.2f} of {len(rows)}")
    for r in rows[:: max(1, len(rows) // 12)]: print("  ", r["task"], r["right"], r["named"], "| found", r["present_found"], "| scene", r["scene"])
    return rows
out = {"novel": run("novel", "novel-object", ["unseen"]), "id_unseen": run("id_test", "train", ["unseen"]),
       "id_direct": run("id_test", "train", ["direct"])}
json.dump(out, open(f"{S}/naming-{tag}.json", "w"), indent=1)

# ---- a trained scorer: s_k(i, n) = tau * e_i^T (I + W_k) e_n over the catalog, fit on the
# training instructions (in-distribution direct + intention) and the grounding tasks' direct ones
from intentionvla.sim.objects import load_catalog
texts, labels = [], []
for tid in suite_tasks("train"):
    task = get_task(tid); pair = (get_object(task.target).description, get_object(task.placement).description)
    for ins in (task.direct, *task.intention):
        texts.append(ins); labels.append([ALL.index(pair[0]), ALL.index(pair[1])])
cat = load_catalog()
MOV = ["phone", "glue_stick", "marker", "rag", "pencil_box"]
GR = [n for n in cat if n.startswith(("plate_", "storage_box_", "pencil_box_big_", "mat_"))]
for m in MOV:
    for gname in GR:
        rel = "in" if cat[gname].container else "on"
        texts.append(f"Put the {cat[m].description} {rel} the {cat[gname].description}.")
        labels.append([ALL.index(cat[m].description), ALL.index(cat[gname].description)])
E_i, Y = emb(texts), torch.tensor(labels)
W = torch.zeros(2, 384, 384, requires_grad=True); log_tau = torch.tensor(3.0, requires_grad=True)
opt = torch.optim.AdamW([W, log_tau], lr=1e-3, weight_decay=0.0)
for step in range(400):
    s = torch.einsum("bi,kij,aj->bka", E_i, torch.eye(384) + W, A) * log_tau.exp()  # (B, 2, A)
    loss = torch.nn.functional.cross_entropy(s.reshape(-1, len(ALL)), Y.reshape(-1)) + 1e-2 * (W ** 2).sum()
    opt.zero_grad(); loss.backward(); opt.step()
print("scorer fit: loss", round(loss.item(), 3), "train acc", (s.argmax(-1) == Y).float().mean().item())
def trained_sim(ins, k):
    with torch.no_grad(): return (emb([ins]) @ (torch.eye(384) + W[k]) @ A.T)[0]
def run_trained(name, suite, kinds):
    t, _ = load(name)
    ep = t["episode"].numpy(); first = [int(np.flatnonzero(ep == e)[0]) for e in np.unique(ep)]
    ids = suite_tasks(suite); right = []
    for fi in first:
        task = get_task(ids[int(ep[fi]) % len(ids)])
        truth = (get_object(task.target).description, get_object(task.placement).description)
        maps = t["maps"][fi:fi+1].float().expand(len(ALL), -1, -1); st = t["raw_state"][fi:fi+1].expand(len(ALL), -1)
        with torch.no_grad():
            p = torch.sigmoid(presence(loc(maps, st, torch.cat([A, A], 1)).heat.amax(-1, keepdim=True)).squeeze(-1))
        for kind in kinds:
            for ins in task.instructions(kind):
                named = []
                for k in range(2):
                    sim = trained_sim(ins, k)
                    cand = (p[:, k] > 0.5).nonzero().flatten().tolist() or list(range(len(ALL)))
                    named.append(ALL[max(cand, key=lambda c: sim[c])])
                right.append(tuple(named) == truth)
    print("trained scorer", name, suite, kinds, f"{np.mean(right):.2f} of {len(right)}")
run_trained("novel", "novel-object", ["unseen"]); run_trained("id_test", "train", ["unseen"]); run_trained("id_test", "train", ["direct", "intention"])
torch.save({"W": W.detach(), "ALL": ALL}, f"{S}/scorer-{tag}.pt")
