"""First-frame naming with the verifier's presence: per slot, among the catalog names the
verifier finds (p > 0.5), the one the instruction scores highest; right if the pose it gives
(localized by that name) lands within 3 cm of the true object's."""
import sys, numpy as np, torch
tag = sys.argv[1]
exec(open("/work/scratch/openvocab/verify.py").read().split("ver = Verify()")[0].split("tr = [frames")[0])
exec("class Verify" + open("/work/scratch/openvocab/verify.py").read().split("class Verify")[1].split("ver = Verify()")[0])
ver = Verify(); ver.load_state_dict(torch.load(f"{S}/verify-{tag}.pt", weights_only=True, weights_only=True))
sc = torch.load(f"{S}/scorer-{tag}.pt", weights_only=True, weights_only=True)
from intentionvla.sim.tasks import get_task, suite_tasks
from intentionvla.sim.objects import get_object
def run(name, suite, kinds, W):
    t = frames(name); ep = t["episode"].numpy(); first = [int(np.flatnonzero(ep == e)[0]) for e in np.unique(ep)]
    ids = suite_tasks(suite); exact, placed = [], []
    for fi in first:
        task = get_task(ids[int(ep[fi]) % len(ids)])
        m = t["maps"][fi:fi+1].expand(len(ALL), -1, -1); st = t["raw_state"][fi:fi+1].expand(len(ALL), -1)
        every = torch.arange(len(ALL))[:, None].expand(-1, 2)
        with torch.no_grad(): p = torch.sigmoid(ver(pooled(m, st, every), A[every]))
        for kind in kinds:
            for ins in task.instructions(kind):
                e = emb([ins]); named = []
                for k in range(2):
                    sim = (e @ (torch.eye(384) + W[k]) @ A.T)[0]
                    cand = (p[:, k] > 0.5).nonzero().flatten().tolist() or list(range(len(ALL)))
                    named.append(max(cand, key=lambda c: sim[c]))
                exact.append((ALL[named[0]], ALL[named[1]]) == t["pair"][fi])
                with torch.no_grad():
                    est = loc.predict(t["maps"][fi:fi+1].float(), t["raw_state"][fi:fi+1], torch.cat([A[named[0]], A[named[1]]])[None])[0]
                true = t["env_state"][fi]
                placed.append(bool((est[:2] - true[:2]).norm() < 0.03 and (est[5:7] - true[5:7]).norm() < 0.03))
    print(f"{name:8s} {kinds} W={'trained' if W.abs().sum() else 'zero-shot'}: names exact {np.mean(exact):.2f}, both poses within 3 cm {np.mean(placed):.2f} of {len(exact)}")
for W in (torch.zeros_like(sc["W"]), sc["W"]):
    run("novel", "novel-object", ["unseen"], W); run("id_test", "train", ["unseen"], W); run("id_test", "train", ["intention"], W)
