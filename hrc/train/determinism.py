"""One seeded, deterministic torch setup for a training run (docs/training.md, Reproducibility).

Inside ``seeded(seed, threads)``: torch's global RNG seeded (weight init and
dropout masks draw from it; the caller's RNG state is restored afterwards),
``threads`` intra-op threads, ``torch.use_deterministic_algorithms(True)`` and
float32 as the default dtype. Numpy randomness (the validation split, the data
order) comes from generators seeded from the same seed, never from the global
numpy state.

What this buys: the same seed, data, thread count and torch build give
bit-identical weights. What it cannot: BLAS and vectorised kernels pick their
code path from the CPU (AVX2, AVX-512, a vendor's own), and their float
rounding differs between paths, so another CPU may train slightly different
weights; the training is built to converge so that the outcome does not care
(docs/training.md says what was measured).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

#: One thread: a kernel split over several threads may sum in another order, so
#: the bits (not the outcome) can depend on the thread count; one never splits.
DEFAULT_THREADS = 1


def reproducibility_note(threads: int) -> str | None:
    """What a user should know about a run's thread count; None for the default."""
    if threads == DEFAULT_THREADS:
        return None
    return (
        f"training with {threads} torch threads: repeatable with the same thread count, "
        f"but not bit-identical to a run with another (--threads {DEFAULT_THREADS} is)"
    )


@contextmanager
def seeded(seed: int, threads: int = DEFAULT_THREADS) -> Iterator[None]:
    """Run the body with torch seeded and deterministic; restore torch's settings after."""
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    threads_before = torch.get_num_threads()
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    warn_only_before = torch.is_deterministic_algorithms_warn_only_enabled()
    dtype_before = torch.get_default_dtype()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    torch.set_default_dtype(torch.float32)
    try:
        # fork_rng: the caller's global torch RNG is left as it was.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            yield
    finally:
        torch.set_num_threads(threads_before)
        torch.use_deterministic_algorithms(deterministic_before, warn_only=warn_only_before)
        torch.set_default_dtype(dtype_before)
