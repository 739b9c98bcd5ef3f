"""Learning from demonstrations without torch: labelled sequences, evaluation, reports
(docs/training.md). Training itself (torch) lives in ``hrc.train``."""
