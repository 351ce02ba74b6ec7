#!/bin/sh
# gen2 (shipped until gen3, train_runs/gen3.sh, replaced it; gen3 starts from its checkpoint):
# gen1's step-20,000 checkpoint (train_runs/gen1.sh) copied and trained on under a longer
# schedule, 30,000 steps with the same warmup: at step 20,000 the learning rate rises from
# 5e-5 to 3e-4 and decays again to 5e-5 at step 30,000 (commands 4 and 5 of
# engine.evaluation.export.COMMANDS). About 1.2 hours on 2 CPU cores; it resumes from
# train_runs/gen2/ckpt.pt (committed at step 30,000, the schedule finished) whenever that
# exists, and the stream and optimizer state continue bit for bit.
exec sh train_runs/continue.sh gen1 gen2 30000
