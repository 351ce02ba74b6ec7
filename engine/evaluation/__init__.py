"""Evaluation: the study (Table 1), model quality, sampling tuning and weight export."""
