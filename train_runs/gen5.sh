#!/bin/sh
# gen5, the shipped weights (engine/data/generator.pt, generator.json, sampling_tuning.json):
# gen4's step-70,000 checkpoint (train_runs/gen4.sh) copied and trained on under an
# 80,000-step schedule with the same warmup: at step 70,000 the learning rate rises from 5e-5
# to about 8.7e-5 and decays again to 5e-5 at step 80,000 (the last two commands of
# engine.evaluation.export.COMMANDS). About 44 minutes on 2 CPU cores; it resumes from
# train_runs/gen5/ckpt.pt (committed at step 80,000, the schedule finished) whenever that
# exists, and the stream and optimizer state continue bit for bit. It shipped because it beat
# gen4 on the tuning split (the combined pool's curve pick, best setting: median DTW 1.097
# against 1.178); the validation set played no part.
# To ship a generation: python -m engine.evaluation.tune --n 100 --model train_runs/gen5/model.pt,
# set engine.model.generator.SAMPLING to the record's "best", then
# python -m engine.evaluation.export train_runs/gen5/ckpt.pt --eval 500.
exec sh train_runs/continue.sh gen4 gen5 80000
