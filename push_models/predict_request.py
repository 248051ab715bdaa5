"""Validation and packing of batched PredictPush requests (pure; shared by model_server and the
planner's service client). See msg_docs/PredictPush.md."""
from __future__ import annotations

import array

import numpy as np

#: Largest batch one PredictPush request may carry (rows). 100000 rows are 2.4 MB per array;
#: MPPI's largest documented setting (N = 4000) stays far below.
MAX_ROWS = 100_000


#: Largest magnitude accepted in a state or action value. States far outside the training data
#: get an answer (with large uncertainty); beyond this the float32 models overflow, so such
#: values are refused rather than answered with infinities.
MAX_ABS = 1.0e6


class RequestError(ValueError):
    """A malformed request; the message says what was given and what was expected."""


def parse_request(states, actions, max_rows: int = MAX_ROWS):
    """Turn flat row-major arrays into ``([N, 3], [N, 3])`` float64 arrays or raise RequestError.

    Refused: lengths that are not a multiple of 3, unequal N, N = 0, N > ``max_rows``, any
    non-finite value (NaN or infinity), any value beyond +-``MAX_ABS``, and a push length (the
    action's third column, push_common.geometry's L) that is not > 0.
    """
    s = _as_flat(states)
    a = _as_flat(actions)
    if s.size % 3 or a.size % 3:
        raise RequestError(
            f"states has {s.size} and actions {a.size} values; each must be a multiple of 3 "
            "(row-major N x 3)")
    n, m = s.size // 3, a.size // 3
    if n != m:
        raise RequestError(f"states has {n} rows but actions has {m}; they must be equal")
    if n == 0:
        raise RequestError("empty request: N = 0 rows")
    if n > max_rows:
        raise RequestError(f"N = {n} rows exceeds the maximum of {max_rows} per request")
    bad_s = ~np.isfinite(s).reshape(n, 3).all(1)
    bad_a = ~np.isfinite(a).reshape(n, 3).all(1)
    if bad_s.any() or bad_a.any():
        rows = np.flatnonzero(bad_s | bad_a)
        raise RequestError(
            f"non-finite values in {rows.size} row(s), first at row {int(rows[0])}: "
            f"state {s.reshape(n, 3)[rows[0]].tolist()}, "
            f"action {a.reshape(n, 3)[rows[0]].tolist()}")
    big = (np.abs(s.reshape(n, 3)) > MAX_ABS).any(1) | (np.abs(a.reshape(n, 3)) > MAX_ABS).any(1)
    if big.any():
        rows = np.flatnonzero(big)
        raise RequestError(
            f"values beyond +-{MAX_ABS:g} in {rows.size} row(s), first at row {int(rows[0])}: "
            f"state {s.reshape(n, 3)[rows[0]].tolist()}, "
            f"action {a.reshape(n, 3)[rows[0]].tolist()}")
    short = a.reshape(n, 3)[:, 2] <= 0.0
    if short.any():
        rows = np.flatnonzero(short)
        raise RequestError(
            f"push length (the action's third value, m) must be > 0: {rows.size} row(s), first "
            f"at row {int(rows[0])}: action {a.reshape(n, 3)[rows[0]].tolist()}")
    return s.reshape(n, 3), a.reshape(n, 3)


def to_field(values) -> array.array:
    """[N, k] array -> flat ``array.array('d')`` (row-major): what a float64[] field holds.

    Assigning an array.array to a message field is a memory copy; a list is checked element by
    element, which costs milliseconds for large N.
    """
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def from_field(field, columns: int = 3) -> np.ndarray:
    """A float64[] message field -> [N, columns] float64 array (a copy)."""
    return np.array(np.frombuffer(memoryview(field), dtype=np.float64) if isinstance(
        field, array.array) else np.asarray(field, dtype=np.float64)).reshape(-1, columns)


def _as_flat(values) -> np.ndarray:
    if isinstance(values, array.array):
        return np.frombuffer(memoryview(values), dtype=np.float64)
    return np.asarray(values, dtype=np.float64).ravel()
