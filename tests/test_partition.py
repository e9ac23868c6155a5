"""The cell partition of the background grid under MPI (computed identically on every rank,
so it is tested here in serial): blocks, weights, ghost layers."""

from __future__ import annotations

import numpy as np
import pytest

from gimpx.errors import GimpxError
from gimpx.grid import block_owners, ghost_destinations, process_grid


def lattice_ijk(cells):
    n = int(np.prod(cells))
    return np.stack(np.unravel_index(np.arange(n), tuple(cells[::-1]))[::-1], axis=-1)


@pytest.mark.parametrize("cells, parts", [([10], 3), ([4, 12], 2), ([7, 5], 4), ([3, 3, 4], 3),
                                          ([6, 6, 6], 8)])
def test_blocks_are_boxes_of_nearly_equal_size(cells, parts):
    cells = np.array(cells)
    owners = block_owners(cells, parts)
    counts = np.bincount(owners, minlength=parts)
    assert counts.size == parts and counts.min() > 0
    dims = process_grid(cells, parts)
    assert np.prod(dims) == parts
    ijk = lattice_ijk(cells)
    for rank in range(parts):  # each block is a box: its cell count = product of its extents
        mine = ijk[owners == rank]
        extent = mine.max(axis=0) - mine.min(axis=0) + 1
        assert np.prod(extent) == mine.shape[0]
        assert np.all(extent >= cells // dims) and np.all(extent <= -(-cells // dims))


def test_weighted_blocks_balance_the_particles():
    """A column filling 12 of 14 cells: 6 + 6 loaded cells on 2 ranks (not 7 + 5)."""
    cells = np.array([1, 14])
    weights = np.r_[np.full(12, 16.0), np.zeros(2)]
    owners = block_owners(cells, 2, weights)
    assert np.bincount(owners, weights=weights).tolist() == [96.0, 96.0]
    owners3 = block_owners(cells, 3, weights)
    assert np.bincount(owners3, weights=weights).tolist() == [64.0, 64.0, 64.0]
    square = np.array([8, 8])
    w = np.zeros(64)
    w[:32] = 1.0  # the lower half holds all the material
    load = np.bincount(block_owners(square, 4, w), weights=w, minlength=4)
    assert load.max() <= 1.5 * load.mean()
    with pytest.raises(GimpxError, match="cell_weights"):
        block_owners(square, 4, np.ones(3))


def test_too_many_ranks_is_refused():
    with pytest.raises(GimpxError, match="cannot be split among 5 MPI ranks"):
        process_grid(np.array([2, 2]), 5)


@pytest.mark.parametrize("layers", [1, 2])
def test_ghost_destinations_are_every_rank_within_the_layers(layers):
    cells = np.array([6, 5])
    owners = block_owners(cells, 4)
    data, offsets = ghost_destinations(cells, owners, layers)
    ijk = lattice_ijk(cells)
    for c in range(owners.size):
        dest = data[offsets[c]:offsets[c + 1]]
        assert dest[0] == owners[c]
        near = np.max(np.abs(ijk - ijk[c]), axis=1) <= layers  # Chebyshev neighbourhood
        expected = set(owners[near].tolist()) - {owners[c]}
        assert set(dest[1:].tolist()) == expected and len(dest) == len(set(dest.tolist()))
