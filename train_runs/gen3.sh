#!/bin/sh
# gen3 (shipped before gen4; gen4 starts from its final checkpoint): gen2's step-30,000
# checkpoint (train_runs/gen2.sh) copied and trained on under a 50,000-step schedule with the
# same warmup: at step 30,000 the learning rate rises from 5e-5 to about 3.9e-4 and decays
# again to 5e-5 at step 50,000 (the fifth and sixth commands of
# engine.evaluation.export.COMMANDS). About 2 hours on 2 CPU cores; it resumes from
# train_runs/gen3/ckpt.pt (committed at step 50,000, the schedule finished) whenever that
# exists, and the stream and optimizer state continue bit for bit. The shipped weights are
# gen4's: train_runs/gen4.sh.
exec sh train_runs/continue.sh gen2 gen3 50000
