"""The compiled log-format kernel (ranger_driver/_logfast.c) against logformat's tables:
``format_table_indexes`` gives the same bytes (or None) with and without it for every table
value, values outside the table, any stride (an inverted scan's view) and size. Skipped
where the kernel was not built; the pure path is selected by ``logformat._native = None``
here, so ``RANGER_DRIVER_PURE`` does not matter."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver import logformat as fmt

try:
    kernel = importlib.import_module("ranger_driver._logfast")
except ImportError:  # built without a C compiler: the tables are all there is
    pytest.skip("the compiled log-format kernel is not built", allow_module_level=True)


def both(values: np.ndarray, table: np.ndarray) -> tuple[bytes | None, bytes | None]:
    """(kernel, tables) of ``format_table_indexes``."""
    saved = fmt._native
    try:
        fmt._native = kernel
        native = fmt.format_table_indexes(values, table)
        fmt._native = None
        pure = fmt.format_table_indexes(values, table)
    finally:
        fmt._native = saved
    return native, pure


@pytest.mark.parametrize("table", [fmt.MM_TABLE, fmt.INT_TABLE], ids=["mm", "int"])
def test_every_table_value_formats_as_its_entry(table):
    every = np.arange(fmt.TABLE_MAX + 1, dtype=np.int64)
    native, pure = both(every, table)
    assert native is not None and native == pure
    assert native.split(b" ")[:-1] == [fmt.table_entry(table, i)[:-1] for i in range(every.size)]


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.integers(0, 70000)
        | st.integers(-(2**63), 2**63 - 1)
        | st.sampled_from([-1, 65535, 65536]),
        max_size=300,
    ),
    st.sampled_from([1, 1, 2, 3, -1]),
    st.booleans(),
)
def test_kernel_and_tables_agree_on_any_values_and_strides(values, step, mm):
    arr = np.array(values, np.int64)[::step]
    native, pure = both(arr, fmt.MM_TABLE if mm else fmt.INT_TABLE)
    assert native == pure


def test_kernel_takes_only_1d_int64():
    with pytest.raises(TypeError):
        kernel.format_table(np.arange(3, dtype=np.int32), True)
    with pytest.raises(TypeError):
        kernel.format_table(np.zeros((2, 2), np.int64), True)
