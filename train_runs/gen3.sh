#!/bin/sh
# gen3 (in progress, not shipped): the shipped gen2 weights (train_runs/gen2.sh, step 30,000)
# trained on under a 50,000-step schedule with the same warmup (the learning rate rises from
# 5e-5 to about 3.9e-4 at step 30,000, then decays to 5e-5 at step 50,000). It starts from
# gen2's committed checkpoint and resumes from train_runs/gen3/ckpt.pt (committed at the
# step it reached) whenever that exists. Ship it only if it beats gen2 on the tuning split:
# python -m engine.model.tune --n 100 --model train_runs/gen3/model.pt --out FILE, compare
# with engine/data/sampling_tuning.json, then tune, set SAMPLING and export as in gen2.sh.
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
if [ ! -f train_runs/gen3/ckpt.pt ]; then
  mkdir -p train_runs/gen3 && cp train_runs/gen2/ckpt.pt train_runs/gen3/ckpt.pt
fi
python -m engine.model.train train_runs/gen3 --steps 50000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
