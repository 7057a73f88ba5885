"""The compiled law's records: the option vector is read by name, the layout table places
every output and optional input where the views say."""

from __future__ import annotations

import numpy as np

from visadapt.laws import stage_records as R


def test_the_option_indices_name_the_fields_in_order():
    names = [n.upper() for n in R.StageOptions._fields]
    assert [getattr(R, n) for n in names] == list(range(len(names)))
    opts = R.StageOptions(*range(len(names)))
    assert np.array_equal(opts.array(), np.arange(len(names), dtype=float))


def test_the_layout_places_outputs_and_optional_inputs_without_overlap():
    arrays = [np.full(shape, float(i)) for i, shape in enumerate(
        [(3, 4), (5,), (6, 2), (6,), (2,), (2, 6, 3), (2, 6), (2,), (3,), (2, 2), (3, 3)])]
    outputs = ((2,), (4, 7), (4,), (7,), (7,), (7,), (9,), (2, 7))
    optional = ((2, 6), (2, 7, 6), (2, 7, 6), (2, 6), (2, 7))
    lay = R.StageLayout(arrays, np.arange(4), np.arange(5), outputs, optional)
    out = np.arange(lay.out_size, dtype=float)
    views = lay.outputs(out)
    assert [v.shape for v in views] == list(outputs)
    assert sum(v.size for v in views) == lay.out_size == out.size
    assert np.array_equal(np.concatenate([v.ravel() for v in views]), out)  # in order, disjoint
    buf = np.zeros(lay.optional_size)
    lay.optional(buf, R.POSTURE)[:] = 7.0
    assert buf[-14:].tolist() == [7.0] * 14 and not buf[:-14].any()
    table = lay.ints[:4 * R.N_ENTRIES].reshape(R.N_ENTRIES, 4)
    o, n = table[R.INDICES, :2]
    assert lay.ints[o:o + n].tolist() == list(range(5))
    o, r, c = table[R.EP0, :3]
    assert np.array_equal(lay.consts[o:o + r * c].reshape(r, c), arrays[R.EP0])
