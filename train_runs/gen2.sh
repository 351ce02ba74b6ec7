#!/bin/sh
# gen2 (shipped until gen3, train_runs/gen3.sh, replaced it; gen3 starts from its checkpoint):
# gen1's step-20,000 checkpoint (train_runs/gen1.sh) copied and trained on under a longer
# schedule, 30,000 steps with the same warmup: at step 20,000 the learning rate rises from
# 5e-5 to 3e-4 and decays again to 5e-5 at step 30,000 (commands 4 and 5 of
# engine.model.export.COMMANDS). About 1.2 hours on 2 CPU cores; it resumes from
# train_runs/gen2/ckpt.pt (committed at step 30,000, the schedule finished) whenever that
# exists, and the stream and optimizer state continue bit for bit.
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
if [ ! -f train_runs/gen2/ckpt.pt ]; then
  mkdir -p train_runs/gen2 && cp train_runs/gen1/ckpt.pt train_runs/gen2/ckpt.pt
fi
python -m engine.model.train train_runs/gen2 --steps 30000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
python -m engine.model.tune --n 100 --model train_runs/gen2/model.pt
# set engine.model.generator.SAMPLING to the "best" of engine/data/sampling_tuning.json, then:
python -m engine.model.export train_runs/gen2/ckpt.pt --eval 500
