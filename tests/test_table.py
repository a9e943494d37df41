"""Table: CSV round trip, NaN refusal, errors naming the file."""

import numpy as np
import pytest

from katimage.errors import InputError
from katimage.table import Table, read_csv


def test_csv_round_trip(tmp_path):
    t = Table({"image": ["a.tif", "b.tif"], "label": [1, 2], "d_um": [10.5, 1 / 3], "edge": [True, False]})
    t.to_csv(tmp_path / "t.csv")
    back = read_csv(tmp_path / "t.csv", required=["d_um"])
    assert back.columns == t.columns
    assert back["label"].dtype.kind == "i" and back["edge"].dtype == bool
    np.testing.assert_allclose(back["d_um"], t["d_um"], rtol=1e-9)


def test_nan_is_refused_and_columns_checked(tmp_path):
    with pytest.raises(InputError, match="NaN"):
        Table({"d_um": [1.0, np.nan]}).to_csv(tmp_path / "x.csv")
    with pytest.raises(InputError, match="rows"):
        Table({"a": [1, 2], "b": [1]})
    (tmp_path / "p.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match=r"p\.csv: missing column\(s\) d_um"):
        read_csv(tmp_path / "p.csv", required=["d_um"])


def test_empty_table_and_concat():
    t = Table({"d_um": [1.0]})
    both = Table.concat([t, Table({"d_um": np.array([], float)}), t])
    assert len(both) == 2
