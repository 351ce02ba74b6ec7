#!/bin/sh
# Reproduces engine/data/generator.pt / generator.json and engine/data/sampling_tuning.json
# (the commands of engine.model.export.COMMANDS, then the export and the sampling tuning).
# About 3 hours on 2 CPU cores; each step resumes from train_runs/gen1/ckpt.pt.
set -e
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
python -m engine.model.train train_runs/gen1 --steps 14000 --stop-at 9000 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
python -m engine.model.train train_runs/gen1 --steps 24000 --warmup 700 --stop-at 10000 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
python -m engine.model.train train_runs/gen1 --steps 20000 --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
python -m engine.model.tune --n 100 --model train_runs/gen1/model.pt
# set engine.model.generator.SAMPLING to the "best" of engine/data/sampling_tuning.json, then:
python -m engine.model.export train_runs/gen1/ckpt.pt --eval 500
