set -e
export MUJOCO_GL=egl
P=.venv/bin/python; S=/work/scratch/openvocab
$P $S/collect.py novel-object 30 900000 $S/novel.safetensors 2>&1 | grep -v Loading | tail -2
$P $S/collect.py train 72 800000 $S/id.safetensors 2>&1 | grep -v Loading | tail -2
$P $S/collect.py ground 240 700000 $S/ground.safetensors 2>&1 | grep -v Loading | tail -2
echo done
