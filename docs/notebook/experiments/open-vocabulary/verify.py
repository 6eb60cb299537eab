"""Presence by verification: the frozen name-conditioned localizer looks for a name; a
bilinear head on the features pooled under its keypoint says whether that is the named
object. Negatives: names seen in training but absent from the frame."""
import sys, json, numpy as np, torch
sys.argv = [sys.argv[0], "novel", "0", sys.argv[1]]
exec(open("/work/scratch/openvocab/train_loc.py").read().split("data = [load(s)")[0])  # helpers
from safetensors import safe_open
torch.manual_seed(0)
ck = torch.load(f"{S}/loc-{tag}.pt", weights_only=True, weights_only=True)
loc = ObjectLocalizer(784, 128, 768, fine_channels=FINE_MAP_CHANNELS, readout="per-object"); loc.load_state_dict(ck["loc"]); loc.eval()
with safe_open(f"{S}/novel.safetensors", "pt") as f: ALL = f.metadata()["all"].split("|")
A = emb(ALL)
grab = {}
for k, mlp in enumerate(loc.object_mlps):
    mlp.register_forward_hook(lambda m, inp, out, k=k: grab.__setitem__(k, inp[0][:, 2:2 + 2 * loc.width].detach()))
def pooled(maps, state, names):  # names (B, 2) indices into ALL -> (B, 2, 2W)
    with torch.no_grad(): loc(maps.float(), state, torch.cat([A[names[:, 0]], A[names[:, 1]]], 1))
    return torch.stack([grab[0], grab[1]], 1)
def frames(name):
    t, _ = load(name); t["idx"] = torch.tensor([[ALL.index(a), ALL.index(b)] for a, b in t["pair"]]); return t
tr = [frames("ground"), frames("id")]
seen = sorted({int(i) for t in tr for i in t["idx"].flatten()})
feats, names, labels = [], [], []
g = torch.Generator().manual_seed(0)
for t in tr:
    n = t["maps"].shape[0]
    for i in range(0, n, 256):
        m, st, idx, pres = t["maps"][i:i+256], t["raw_state"][i:i+256], t["idx"][i:i+256], t["present"][i:i+256]
        feats.append(pooled(m, st, idx)); names.append(idx); labels.append(torch.ones(len(idx), 2))
        for _ in range(3):
            neg = torch.tensor(seen)[torch.randint(len(seen), idx.shape, generator=g)]
            absent = ~(neg[..., None] == pres[:, None, :]).any(-1)  # (B, 2)
            feats.append(pooled(m, st, neg)); names.append(neg); labels.append((~absent).float())
F_, N_, Y_ = torch.cat(feats), torch.cat(names), torch.cat(labels)
print("pairs", F_.shape, "positives", Y_.mean().item(), flush=True)
class Verify(torch.nn.Module):
    def __init__(s):
        super().__init__(); s.f = torch.nn.Sequential(torch.nn.LayerNorm(2 * loc.width), torch.nn.Linear(2 * loc.width, 128), torch.nn.GELU(), torch.nn.Linear(128, 64))
        s.e = torch.nn.Linear(384, 64); s.b = torch.nn.Parameter(torch.zeros(2))
    def forward(s, f, e):  # f (B, 2, 2W), e (B, 2, 384) -> (B, 2) logits
        return (s.f(f) * s.e(e)).sum(-1) + s.b
ver = Verify(); opt = torch.optim.AdamW(ver.parameters(), 1e-3, weight_decay=0.01)
for step in range(3000):
    i = torch.randint(len(F_), (512,), generator=g)
    loss = torch.nn.functional.binary_cross_entropy_with_logits(ver(F_[i], A[N_[i]]), Y_[i])
    opt.zero_grad(); loss.backward(); opt.step()
    if step % 1000 == 0: print(step, loss.item(), flush=True)
torch.save(ver.state_dict(), f"{S}/verify-{tag}.pt")
def check(name):
    t = frames(name); ep = t["episode"].numpy(); first = [int(np.flatnonzero(ep == e)[0]) for e in np.unique(ep)]
    rows = []
    for fi in first:
        m = t["maps"][fi:fi+1].expand(len(ALL), -1, -1); st = t["raw_state"][fi:fi+1].expand(len(ALL), -1)
        every = torch.arange(len(ALL))[:, None].expand(-1, 2)
        with torch.no_grad(): p = torch.sigmoid(ver(pooled(m, st, every), A[every]))  # (A, 2)
        scene = set(t["present"][fi].tolist())
        found = set((p.max(1).values > 0.5).nonzero().flatten().tolist())
        rows.append(dict(hit=len(found & scene) / len(scene), false=len(found - scene), pair=t["pair"][fi],
                         pair_found=[bool(p[ALL.index(t["pair"][fi][k]), k] > 0.5) for k in range(2)],
                         extra=sorted(ALL[i] for i in found - scene)))
    print(name, "scene objects found", np.mean([r["hit"] for r in rows]).round(2), "false per frame", np.mean([r["false"] for r in rows]).round(2),
          "pair found", np.mean([all(r["pair_found"]) for r in rows]).round(2))
    for r in rows[:6]: print("   ", r["pair"], r["pair_found"], r["extra"])
check("novel"); check("id_test")
