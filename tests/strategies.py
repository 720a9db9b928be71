"""Hypothesis strategies named after the domain objects of the paper."""

import numpy as np
import torch
from hypothesis import strategies as st

finite = st.floats(-50, 50, allow_nan=False, width=32)


@st.composite
def horizon_sets(draw, max_h: int = 12, max_n: int = 5):
    """A horizon set h_1 <= ... <= h_N, as a tuple of ints; one in four repeats a horizon (the
    identical-horizon ablation), the rest are strictly increasing."""
    hs = draw(st.lists(st.integers(1, max_h), min_size=1, max_size=max_n, unique=draw(st.integers(0, 3)) > 0))
    return tuple(sorted(hs))


def _tensor(draw, shape, elements=finite):
    n = int(np.prod(shape))
    vals = draw(st.lists(elements, min_size=n, max_size=n))
    return torch.tensor(vals, dtype=torch.float32).reshape(shape)


@st.composite
def gate_logits(draw, horizons, batch=None, elements=finite):
    """Gate logits g (B, N, H) for a horizon set."""
    B = batch or draw(st.integers(1, 3))
    return _tensor(draw, (B, len(horizons), horizons[-1]), elements)


@st.composite
def action_chunks(draw, shape):
    """Action chunks (or any elementwise quantity) of the given shape."""
    return _tensor(draw, shape)


@st.composite
def horizon_problems(draw, max_h: int = 12, max_n: int = 5, act_dim=None):
    """A horizon set with matching gate weights alpha (B, N, H) and per-horizon chunks
    (B, N, H, D), the latter holding garbage at padded slots."""
    from moh import gate_softmax, horizon_mask

    hs = draw(horizon_sets(max_h, max_n))
    B = draw(st.integers(1, 3))
    D = act_dim or draw(st.integers(1, 3))
    alpha = gate_softmax(draw(gate_logits(hs, B)), hs)
    per_h = _tensor(draw, (B, len(hs), hs[-1], D))
    per_h = torch.where(horizon_mask(hs)[None, :, :, None], per_h, torch.tensor(1e6))
    return hs, alpha, per_h
