"""gimpx.memory: large arrays from glibc's heap, freed memory kept for the next load step."""

import numpy as np
import pytest

from gimpx.memory import ENVIRONMENT, heap_bytes, keep_freed_memory

SIZE = 64 * 2**20  # above glibc's largest mmap threshold (32 MiB)


@pytest.fixture
def glibc():
    if heap_bytes() is None:
        pytest.skip("needs glibc 2.33 or later (mallinfo2)")
    yield
    keep_freed_memory(False)


def test_large_arrays_come_from_the_heap_and_stay_there(glibc, monkeypatch):
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    keep_freed_memory(False)
    _, mmapped = heap_bytes()
    a = np.ones(SIZE // 8)
    assert heap_bytes()[1] - mmapped >= SIZE  # glibc's default: an mmapped block
    del a
    assert keep_freed_memory()
    arena, mmapped = heap_bytes()
    b = np.ones(SIZE // 8)
    grown, mmapped_after = heap_bytes()
    assert mmapped_after - mmapped < SIZE and grown - arena >= SIZE  # from the heap
    del b
    assert heap_bytes()[0] >= grown  # kept in the process after the free
    c = np.ones(SIZE // 8)  # served by the kept memory: the heap does not grow again
    assert heap_bytes()[0] <= grown + 2**20
    del c


def test_the_environment_variable_leaves_the_allocator_alone(glibc, monkeypatch):
    monkeypatch.setenv(ENVIRONMENT, "0")
    assert keep_freed_memory() is False
    _, mmapped = heap_bytes()
    a = np.ones(SIZE // 8)
    assert heap_bytes()[1] - mmapped >= SIZE
    del a
