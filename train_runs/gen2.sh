#!/bin/sh
# gen2: gen1 (the shipped weights, step 20,000) trained on under a longer schedule, 30,000
# steps with the same warmup: at step 20,000 the learning rate rises from 5e-5 to 3e-4 and
# decays again to 5e-5 at step 30,000. It starts from gen1's committed checkpoint and resumes
# from train_runs/gen2/ckpt.pt (committed at the step it reached) whenever that exists; the
# stream and the optimizer state continue bit for bit. Not shipped until it is finished and
# beats gen1 on the tuning split (then: tune, set SAMPLING, export, as in gen1.sh).
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
if [ ! -f train_runs/gen2/ckpt.pt ]; then
  mkdir -p train_runs/gen2
  cp train_runs/gen1/ckpt.pt train_runs/gen2/ckpt.pt
fi
python -m engine.model.train train_runs/gen2 --steps 30000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
