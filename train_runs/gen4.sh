#!/bin/sh
# gen4 (shipped before gen5; gen5 starts from its final checkpoint): gen3's step-50,000
# checkpoint (train_runs/gen3.sh) copied and trained on under a 70,000-step schedule with the
# same warmup: at step 50,000 the learning rate rises from 5e-5 to about 2.3e-4 and decays
# again to 5e-5 at step 70,000 (the seventh and eighth commands of
# engine.evaluation.export.COMMANDS). About 2.6 hours on 2 CPU cores; it resumes from
# train_runs/gen4/ckpt.pt (committed at step 70,000, the schedule finished) whenever that
# exists, and the stream and optimizer state continue bit for bit. It replaced gen3 because it
# beat it on the tuning split (the combined pool's curve pick, best setting: median DTW 1.178
# against 1.243). The shipped weights are gen5's: train_runs/gen5.sh.
exec sh train_runs/continue.sh gen3 gen4 70000
