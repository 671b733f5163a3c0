"""The authors' layout: writer → reader round trip, resumability, errors, data_stub."""

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from rgbdvs.batching import collate
from rgbdvs.data import (AuthorsLayoutDataset, file_id, write_dataset,
                         yaml_folder)
from rgbdvs.synthetic import generate_sample

STUB = Path(__file__).resolve().parents[1] / "data_stub"
S = 32
SIZES = {"train": 2, "val": 1, "test": 1}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("layout")
    made = write_dataset(root, "A", sizes=SIZES, seed=5, image_size=S, workers=0, progress=False)
    assert made == SIZES
    return root


def test_round_trip_equals_to_tensors(written):
    for split in ("train", "val", "test"):
        ds = AuthorsLayoutDataset(written, ("A", split))
        assert len(ds) == SIZES[split]
        for i in range(len(ds)):
            item, ref = ds[i], generate_sample("A", split, i, seed=5, image_size=S).to_tensors()
            for key in ("rgb", "dvs", "depth", "seg"):
                assert item[key].dtype == torch.float32
                assert torch.equal(item[key], ref[key]), (split, i, key)
            for key in ("index", "town", "region", "weather", "time_of_day", "ego_speed", "seed"):
                assert item["meta"][key] == ref["meta"][key]
    events = AuthorsLayoutDataset(written, "Tr1", rasterize_events=True)[1]
    assert torch.equal(events["dvs"], AuthorsLayoutDataset(written, "Tr1")[1]["dvs"])
    bgr = AuthorsLayoutDataset(written, "Tr1", channel_order="bgr")[0]["rgb"]
    assert torch.equal(bgr, AuthorsLayoutDataset(written, "Tr1")[0]["rgb"].flip(1))


def test_layout_names_and_yaml(written):
    assert yaml_folder("A", "train") == "Tr1" and yaml_folder("A", "test") == "Te2"
    assert yaml_folder("B", "val") == "Va1"
    info = yaml.safe_load((written / "Te2" / "data_infon.yml").read_text())
    assert info["test_idx"] == [file_id("town02", 0)] == ["2000000.png"]
    assert info["n_total"] == 1 and info["n_seg_class"] == 6 and len(info["seg_colors"]) == 6
    assert (written / "TrSet" / "segmentation_ri_min" / f"1000001_{S}.npy").is_file()
    assert (written / "TrSet" / "events_r" / "1000001.npy").is_file()
    # DVS PNGs: 3 channels, green empty.
    import cv2
    dvs = cv2.imread(str(written / "TrSet" / "dvs_f" / "1000000.png"), cv2.IMREAD_UNCHANGED)
    assert dvs.shape == (S, S, 3) and dvs[..., 1].max() == 0


def test_resume_skips_written_samples(written):
    again = write_dataset(written, "A", sizes={"train": 3, "val": 1, "test": 1}, seed=5, image_size=S,
                          workers=0, progress=False)
    assert again == {"train": 1, "val": 0, "test": 0}
    assert len(AuthorsLayoutDataset(written, "Tr1")) == 3
    with pytest.raises(ValueError, match="seed"):
        write_dataset(written, "A", sizes={"train": 1}, splits=("train",), seed=6, image_size=S,
                      workers=0, progress=False)


def test_missing_and_corrupt_files_name_the_path(written, tmp_path):
    import shutil
    root = tmp_path / "copy"
    shutil.copytree(written, root)
    png = root / "TrSet" / "rgb_l" / "1000000.png"
    png.unlink()
    with pytest.raises(FileNotFoundError, match=str(png)):
        AuthorsLayoutDataset(root, "Tr1")[0]
    png = root / "TrSet" / "depth_f" / "1000001.png"
    png.write_bytes(b"not a png")
    with pytest.raises(ValueError, match=str(png)):
        AuthorsLayoutDataset(root, "Tr1")[1]
    npy = root / "VaSet" / "segmentation_f_min" / f"2000000_{S}.npy"
    npy.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ValueError, match=str(npy)):
        AuthorsLayoutDataset(root, "Va2")[0]
    with pytest.raises(FileNotFoundError, match="data_infon.yml"):
        AuthorsLayoutDataset(root, "Tr2")


def test_generated_samples_collate_into_a_batch():
    samples = [generate_sample("B", "val", i, seed=1, image_size=S).to_tensors() for i in range(2)]
    batch = collate(samples)
    assert batch["rgb"].shape == (2, 4, 3, S, S) and batch["seg"].shape == (2, 4, 6, S, S)
    assert batch["meta"]["index"] == [0, 1] and batch["meta"]["town"] == ["town01", "town01"]
    with pytest.raises(ValueError, match="empty batch"):
        collate([])


def test_data_stub_reads():
    folders = ("Tr1", "Va2", "Te2", "Tr2", "Va1", "Te1")
    for folder in folders:
        ds = AuthorsLayoutDataset(STUB, folder)
        assert len(ds) == 2
        item = ds[1]
        V, C, H, W = item["rgb"].shape
        assert (V, C) == (4, 3) and item["seg"].shape == (4, 6, H, W)
        assert 0.0 <= float(item["depth"].min()) and float(item["depth"].max()) <= 1.0
        assert np.isin(item["seg"].numpy(), [0.0, 1.0]).all()
        assert item["meta"]["town"] == f"town0{folder[2]}"


@pytest.mark.parametrize("channels", [3, 4])
def test_frame_readers_give_named_channels(tmp_path, channels):
    import cv2

    from rgbdvs.data import read_dvs, read_rgb
    bgr = np.zeros((2, 3, channels), np.uint8)
    bgr[..., 0], bgr[..., 1], bgr[..., 2] = 10, 20, 30  # as cv2 stores it: blue, green, red
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), bgr)
    assert read_rgb(path, (2, 3)).reshape(-1, 3).tolist() == [[30, 20, 10]] * 6
    assert read_rgb(path, (2, 3), "bgr").reshape(-1, 3).tolist() == [[10, 20, 30]] * 6
    assert read_dvs(path, (2, 3)).reshape(-1, 2).tolist() == [[10, 30]] * 6  # blue is +, red is −


def test_bad_channel_order_names_its_owner():
    from rgbdvs.data import check_channel_order
    with pytest.raises(ValueError, match="FrameFolder: channel_order must be 'rgb' or 'bgr', got 'rbg'"):
        check_channel_order("rbg", "FrameFolder")
    with pytest.raises(ValueError, match="AuthorsLayoutDataset: channel_order"):
        AuthorsLayoutDataset(STUB, "Te2", channel_order="RGB")


def test_dataset_meta_of_a_nested_subset_looks_up_only_its_samples():
    from torch.utils.data import Subset

    from rgbdvs.data import dataset_meta

    class Counting(AuthorsLayoutDataset):
        asked: list = []

        def meta_of(self, i):
            self.asked.append(i)
            return super().meta_of(i)

    data = Counting(STUB, "Te2")
    nested = Subset(Subset(data, [1, 0]), [1])  # → base sample 0
    assert dataset_meta(nested) == [data.meta_of(0)]
    assert data.asked == [0, 0]
    assert dataset_meta(data, [1]) == [data.meta_of(1)]
    listed = type("Listed", (), {"meta": [{"a": 1}, {"a": 2}], "__len__": lambda self: 2})()
    assert dataset_meta(Subset(listed, [1])) == [{"a": 2}]
