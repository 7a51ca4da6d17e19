"""The pieces of the district-cost LPs (the perfect-foresight plan and the receding-horizon aggregator): sparse
rows collected as triplets and handed to HiGHS, and a HiGHS instance that prints nothing."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

from tclflex.core.types import FloatArray, IntArray


@contextlib.contextmanager
def _stdout_silenced() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class SparseRows:
    """The rows of a sparse LP, collected as (row, column, value) triplets, with their bounds."""

    def __init__(self) -> None:
        self.rows: list[IntArray] = []
        self.cols: list[IntArray] = []
        self.vals: list[FloatArray] = []
        self.lower: list[FloatArray] = []
        self.upper: list[FloatArray] = []
        self.n_rows = 0

    def add(self, r: IntArray, c: IntArray, v: FloatArray | float) -> None:
        """Coefficients v of the columns c in the rows r (broadcast)."""
        self.rows.append(np.asarray(r, dtype=np.int64))
        self.cols.append(np.asarray(c, dtype=np.int64))
        self.vals.append(np.broadcast_to(np.asarray(v, dtype=np.float64), np.shape(r)).copy())

    def close(self, lower: FloatArray, upper: FloatArray) -> None:
        """The bounds of the next len(lower) rows, whose coefficients have been added."""
        self.lower.append(np.asarray(lower, dtype=np.float64))
        self.upper.append(np.asarray(upper, dtype=np.float64))
        self.n_rows += len(lower)

    def highs_lp(self, costs: FloatArray, col_lower: FloatArray, col_upper: FloatArray) -> Any:
        """A ``highspy.HighsLp`` of these rows (column-wise), the costs and the column bounds."""
        import highspy

        rows, cols, vals = np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals)
        n_cols = len(costs)
        order = np.lexsort((rows, cols))
        inf = highspy.kHighsInf
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n_cols, self.n_rows
        lp.col_cost_ = np.asarray(costs, dtype=np.float64)
        lp.col_lower_, lp.col_upper_ = np.clip(col_lower, -inf, inf), np.clip(col_upper, -inf, inf)
        lp.row_lower_ = np.clip(np.concatenate(self.lower), -inf, inf)
        lp.row_upper_ = np.clip(np.concatenate(self.upper), -inf, inf)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.searchsorted(cols[order], np.arange(n_cols + 1)).astype(np.int32)
        lp.a_matrix_.index_ = rows[order].astype(np.int32)
        lp.a_matrix_.value_ = vals[order]
        return lp


def quiet_highs() -> Any:
    """A single-threaded ``highspy.Highs`` that prints nothing."""
    import highspy

    with _stdout_silenced():  # HiGHS prints a banner on construction, before any option can stop it
        h = highspy.Highs()  # type: ignore[no-untyped-call]
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    return h
