"""The metrics of ``analysis`` over R runs at once, on (T, R, C) arrays (pure numpy): the helpers
``analysis.run_metrics`` and the one-run metric functions share, so a run in a batch has the bits of
the run alone."""

from __future__ import annotations

import math

import numpy as np


def _select(mask: np.ndarray) -> slice | np.ndarray:
    """``mask`` as a slice where it is a run of True (a view: the same values as the mask's copy)."""
    idx = np.flatnonzero(mask)
    if idx.size and idx[-1] - idx[0] + 1 == idx.size:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return mask


def _time_std(w: np.ndarray) -> np.ndarray:
    """``w.std(axis=0)``. numpy sums a lone column (one run, one vehicle) pairwise and R x C > 1
    columns row by row; a lone column is doubled so that it always sums row by row."""
    if w.ndim == 2:
        return _time_std(w[:, None, :])[0]
    if w.shape[1] * w.shape[2] == 1:
        return np.concatenate([w, w], axis=2).std(axis=0)[:, :1]
    return w.std(axis=0)


def _first_at(v: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(target, step, column) of the first (step, column) of each run where v == target, in the
    order ``nanargmin``/``nanargmax`` of one run's (T, C) array scan it; ValueError if a run has none
    (all NaN), as they raise."""
    bad = np.isnan(target)
    if bad.any():  # a run all NaN: numpy's own ValueError, as that run's nanargmin/nanargmax raise it
        np.nanargmax(v[:, int(np.argmax(bad))])
    at = (v == target[None, :, None]).transpose(1, 0, 2).reshape(v.shape[1], -1).argmax(axis=1)
    step, col = np.divmod(at, v.shape[2])
    return target, step, col


def _max_abs_runs(v: np.ndarray) -> np.ndarray:
    """max |v| over axes 0 and 2 per run, NaN ignored: max(max v, -min v), exactly (+ 0.0: never -0)."""
    return np.fmax(_per_run(np.fmax, v), -_per_run(np.fmin, v)) + 0.0


def _per_run(f: np.ufunc, v: np.ndarray) -> np.ndarray:
    """``f.reduce`` over axes 0 and 2 of (T, R, C), over time first (contiguous rows: numpy's fast
    path; a reduction over both at once is several times slower). For order-free reductions only."""
    return f.reduce(f.reduce(v, axis=0), axis=1)


def _collision_starts(h: np.ndarray, vehicle_length: float) -> np.ndarray:
    below = h < vehicle_length
    starts = below.copy()
    starts[1:] &= ~below[:-1]
    return starts


def _collision_lists(h: np.ndarray, starts: np.ndarray, time: np.ndarray) -> list[list[dict]]:
    step, run, col = np.nonzero(starts)  # by step, then run, then column
    out: list[list[dict]] = [[] for _ in range(h.shape[1])]
    for j, r, k in zip(step.tolist(), run.tolist(), col.tolist()):
        out[r].append({"vehicle": k + 1, "step": j, "time_s": float(time[j]), "headway_m": float(h[j, r, k])})
    return out


def _last_outside(
    h: np.ndarray, h_eq: float | np.ndarray, dev_tail: np.ndarray, tail: int, epsilon: float
) -> np.ndarray:
    """Each run's last step where some |h - h_eq| > epsilon (-1: none), scanned backward from the
    end in chunks that double: a run that ends outside the band is settled by the last rows, one that
    converged after its last excursion (no pass over the rest). ``dev_tail`` is ``h[tail:] - h_eq``,
    already computed; earlier rows are subtracted here, elementwise, so with the same bits."""
    steps, runs = h.shape[0], h.shape[1]
    last = np.full(runs, -1, dtype=np.int64)
    pending = np.arange(runs)
    hi, chunk = steps, 32
    per_run = np.ndim(h_eq) > 0
    while hi > 0 and pending.size:
        lo = max(tail, hi - chunk) if hi > tail else max(0, hi - chunk)
        every = pending.size == runs
        if lo >= tail:
            d = dev_tail[lo - tail : hi - tail] if every else dev_tail[lo - tail : hi - tail, pending]
        else:
            eq = (
                (np.asarray(h_eq)[None, :, None] if every else np.asarray(h_eq)[None, pending, None])
                if per_run
                else h_eq
            )
            d = (h[lo:hi] if every else h[lo:hi, pending]) - eq
        out = np.abs(d) > epsilon  # (rows, pending, C)
        # over the rows first, then the columns (numpy's fast axis; an any over axis 2 is not)
        col_any = out.any(axis=0)
        hit = col_any.any(axis=1)
        col_last = np.where(col_any, hi - 1 - np.argmax(out[::-1], axis=0), -1)
        last[pending[hit]] = col_last[hit].max(axis=1)
        pending = pending[~hit]
        hi, chunk = lo, 2 * chunk
    return last


def _converge_times(last: np.ndarray, time: np.ndarray, hold: float) -> list[float | None]:
    """``time_to_converge`` of each run from its last step outside the band (``_last_outside``)."""
    steps = time.size
    out: list[float | None] = []
    for r in last.tolist():
        after = r + 1  # one past the run's last step outside
        if r < 0:
            out.append(float(time[0]))
        elif after >= steps or time[-1] - time[after] < hold - 1e-9:
            out.append(None)
        else:
            out.append(float(time[after]))
    return out


def _growth_rates(dev: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``growth_rate`` of each run from its windowed (W, R, C) deviations and the window's times:
    half the least-squares slope of ln E, written out (centred sums over each run's contiguous row,
    so the bits do not depend on R); NaN where E vanishes or fewer than two samples are left."""
    energy = np.sum(dev**2, axis=2)  # (W, R): each row over its contiguous columns
    runs = energy.shape[1]
    if t.size < 2:
        return np.full(runs, math.nan)
    ok = np.all(energy > 0, axis=0)
    tc = np.asarray(t, dtype=float) - np.mean(t)
    with np.errstate(divide="ignore", invalid="ignore"):  # ln 0 of the rows set to NaN below
        y = np.log(np.ascontiguousarray(energy.T))  # (R, W)
        yc = y - y.mean(axis=1, keepdims=True)
        rate = np.sum(yc * tc, axis=1) / np.sum(tc * tc) / 2.0
    rate[~ok] = math.nan
    return rate
