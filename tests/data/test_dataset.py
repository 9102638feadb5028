import numpy as np
import pytest

from shared.data.dataset import DatasetError, load_dataset, write_dataset


def test_real_data_layout(exp1_dir):
    ds = load_dataset(exp1_dir)
    assert ds.modalities == ("v", "as", "ah", "h")
    widths = {m: a.shape for m, a in ds.training.items()}
    assert widths == {"v": (17, 25), "as": (17, 25), "ah": (17, 25), "h": (17, 5)}
    assert all(ds.test[m].shape == ds.training[m].shape for m in ds.modalities)
    assert ds.training["h"].sum(axis=1).tolist() == [100] * 17
    # the comma-only-line trap files parse to one row each
    assert ds.test["h"][9].sum() == 100 and ds.test["ah"][13].sum() > 0
    assert ds.labels.tolist() == [1, 2, 2, 2, 3, 3, 3, 4, 5, 5, 5, 6, 6, 6, 7, 7, 7]
    for m in ds.modalities:
        assert ds.training[m].dtype == np.int64
        assert np.all(ds.test[m].sum(axis=1) > 0)


def test_modality_subset(exp1_dir):
    ds = load_dataset(exp1_dir, modalities=["h", "v"])
    assert ds.modalities == ("h", "v") and set(ds.test) == {"h", "v"}
    with pytest.raises(DatasetError, match="available"):
        load_dataset(exp1_dir, modalities=["x"])


def _corpus(rng, n=4):
    train = {"a": rng.integers(0, 5, (n, 3)), "bb": rng.integers(0, 5, (n, 6))}
    test = {m: rng.integers(0, 5, a.shape) for m, a in train.items()}
    return train, test


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    train, test = _corpus(rng)
    write_dataset(tmp_path, train, test, labels=np.array([1, 1, 2, 2]))
    ds = load_dataset(tmp_path)
    assert ds.modalities == ("a", "bb")
    for m in train:
        np.testing.assert_array_equal(ds.training[m], train[m])
        np.testing.assert_array_equal(ds.test[m], test[m])
    assert ds.labels.tolist() == [1, 1, 2, 2]
    write_dataset(tmp_path / "nt", train)
    ds = load_dataset(tmp_path / "nt")
    assert ds.test is None and ds.labels is None


@pytest.mark.parametrize("content, match", [
    ("1,2,x\n", r"line 1, field 3: 'x' is not an integer"),
    ("1,2,3\n1,-2,3\n", r"line 2, field 2: negative"),
    ("1,2,3\n1,2\n", r"line 2: 2 fields, expected 3"),
    ("1,2.5,3\n", r"not an integer"),
    ("1,,3\n", r"field 2: '' is not an integer"),
    (",,,\n\n", r"no data rows"),
])
def test_malformed_training(tmp_path, content, match):
    train, _ = _corpus(np.random.default_rng(1))
    write_dataset(tmp_path, train)
    (tmp_path / "training" / "adata.csv").write_text(content)
    with pytest.raises(DatasetError, match=match) as info:
        load_dataset(tmp_path)
    assert "adata.csv" in str(info.value)


def test_malformed_layout(tmp_path):
    rng = np.random.default_rng(2)
    train, test = _corpus(rng)
    write_dataset(tmp_path, train, test, labels=np.arange(4))
    (tmp_path / "training" / "adata.csv").write_text("1,2,3\n" * 3)
    with pytest.raises(DatasetError, match="bbdata.csv: 4 rows, but adata.csv has 3"):
        load_dataset(tmp_path)
    write_dataset(tmp_path, train, test, labels=np.arange(4))
    (tmp_path / "test" / "object02_bb.csv").write_text("1,2,3,4,5,6\n1,1,1,1,1,1\n")
    with pytest.raises(DatasetError, match="object02_bb.csv: 2 data rows"):
        load_dataset(tmp_path)
    (tmp_path / "test" / "object02_bb.csv").write_text("1,2,3\n")
    with pytest.raises(DatasetError, match="object02_bb.csv, line 1: 3 fields, expected 6"):
        load_dataset(tmp_path)
    (tmp_path / "test" / "object02_bb.csv").unlink()
    with pytest.raises(DatasetError, match="object02_bb.csv: missing test file"):
        load_dataset(tmp_path)
    write_dataset(tmp_path, train, test)
    (tmp_path / "labels.csv").write_text("1\n2\n")
    with pytest.raises(DatasetError, match="labels.csv: 2 rows"):
        load_dataset(tmp_path)
    with pytest.raises(DatasetError, match="no training"):
        load_dataset(tmp_path / "nothing")


def test_write_rejects_bad_arrays(tmp_path):
    with pytest.raises(DatasetError, match="negative"):
        write_dataset(tmp_path, {"a": np.array([[1, -1]])})
    with pytest.raises(DatasetError, match="non-integer"):
        write_dataset(tmp_path, {"a": np.array([[1.5, 1]])})
    with pytest.raises(DatasetError, match="objects"):
        write_dataset(tmp_path, {"a": np.ones((2, 2), int), "b": np.ones((3, 2), int)})
