#!/bin/sh
# gen4 (in progress, not shipped): the shipped gen3 weights (train_runs/gen3.sh, step 50,000)
# trained on under a 70,000-step schedule with the same warmup (the learning rate rises from
# 5e-5 to about 2.3e-4 at step 50,000, then decays to 5e-5 at step 70,000). It starts from
# gen3's committed checkpoint and resumes from train_runs/gen4/ckpt.pt (committed at the
# step it reached) whenever that exists. Ship it only if it beats gen3 on the tuning split:
# python -m engine.model.tune --n 100 --model train_runs/gen4/model.pt --out FILE, compare
# with engine/data/sampling_tuning.json, then set SAMPLING and export as in gen3.sh.
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
if [ ! -f train_runs/gen4/ckpt.pt ]; then
  mkdir -p train_runs/gen4 && cp train_runs/gen3/ckpt.pt train_runs/gen4/ckpt.pt
fi
python -m engine.model.train train_runs/gen4 --steps 70000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
