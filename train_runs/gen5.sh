#!/bin/sh
# gen5, the shipped weights (engine/data/generator.pt, generator.json, sampling_tuning.json):
# gen4's step-70,000 checkpoint (train_runs/gen4.sh) copied and trained on under an
# 80,000-step schedule with the same warmup: at step 70,000 the learning rate rises from 5e-5
# to about 8.7e-5 and decays again to 5e-5 at step 80,000 (the last two commands of
# engine.model.export.COMMANDS). About 44 minutes on 2 CPU cores; it resumes from
# train_runs/gen5/ckpt.pt (committed at step 80,000, the schedule finished) whenever that
# exists, and the stream and optimizer state continue bit for bit. It shipped because it beat
# gen4 on the tuning split (the combined pool's curve pick, best setting: median DTW 1.097
# against 1.178); the validation set played no part. Run with the virtual environment's
# python first on PATH (e.g. PATH=.venv/bin:$PATH sh train_runs/gen5.sh).
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
if [ ! -f train_runs/gen5/ckpt.pt ]; then
  mkdir -p train_runs/gen5 && cp train_runs/gen4/ckpt.pt train_runs/gen5/ckpt.pt
fi
python -m engine.model.train train_runs/gen5 --steps 80000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
python -m engine.model.tune --n 100 --model train_runs/gen5/model.pt
# set engine.model.generator.SAMPLING to the "best" of engine/data/sampling_tuning.json, then:
python -m engine.model.export train_runs/gen5/ckpt.pt --eval 500
