#!/bin/sh
# gen1: the first 20,000 steps of the shipped weights (the first three commands of
# engine.evaluation.export.COMMANDS); train_runs/gen2.sh continues from here to the shipped
# engine/data/generator.pt. About 2.9 hours on 2 CPU cores; each command resumes from
# train_runs/gen1/ckpt.pt (committed at step 20,000, the schedule finished). Runs $PYTHON, or
# python on PATH (the virtual environment's, e.g. PYTHON=.venv/bin/python).
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
"${PYTHON:-python}" -m engine.model.train train_runs/gen1 --steps 14000 --stop-at 9000 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
"${PYTHON:-python}" -m engine.model.train train_runs/gen1 --steps 24000 --warmup 700 --stop-at 10000 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
"${PYTHON:-python}" -m engine.model.train train_runs/gen1 --steps 20000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
