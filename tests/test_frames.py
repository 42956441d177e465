"""The frame store: frames held as step 2 stored them (uint8 RGB, 16-bit depth), read from its files per batch,
and decoded into exactly the floats the float32 copy of every frame gave."""

import numpy as np
import pytest
import torch

from cpdyn.errors import CpdynError
from cpdyn.frames import Frames, garment_relative_depth, load_videos, video_frames
from cpdyn.segmented import StoredFrames, load_segmented, stored_segmented
from tests.test_data_sets import segmented_data_set


def float_input(seg, modality, depth_bits, depth_input) -> torch.Tensor:
    """The float32 input as it was held before the store: every frame scaled once, in numpy."""
    if modality == "rgb":
        return torch.from_numpy(np.ascontiguousarray(seg["rgb"].astype(np.float32).transpose(0, 3, 1, 2) / 255.0))
    scale = 4000.0 if depth_bits == 16 else 255.0
    if depth_input == "garment":
        return torch.from_numpy(garment_relative_depth(seg["depth"], scale)[:, None])
    return torch.from_numpy(np.clip(seg["depth"].astype(np.float32) / scale, 0.0, 1.0)[:, None])


def random_video(rng, frames=7, side=16, depth_bits=16):
    top = 65535 if depth_bits == 16 else 255
    depth = rng.integers(0, top + 1, (frames, side, side)).astype(np.uint16 if depth_bits == 16 else np.uint8)
    depth[:, :4] = 0  # background
    depth[2] = 0  # a frame without a garment pixel
    depth[3, 5:9, 5:9] = rng.integers(500, 900)  # an even count of equal values around the median
    return {"depth": depth, "rgb": rng.integers(0, 256, (frames, side, side, 3)).astype(np.uint8)}


@pytest.mark.parametrize("depth_bits", [16, 8])
@pytest.mark.parametrize("modality, depth_input", [("rgb", "paper"), ("depth", "garment"), ("depth", "paper")])
def test_a_decoded_batch_is_the_float_copys_batch_bit_for_bit(modality, depth_input, depth_bits):
    rng = np.random.default_rng(depth_bits)
    videos = [random_video(rng, depth_bits=depth_bits) for _ in range(3)]
    held = Frames.cat([video_frames(v, modality, depth_bits, depth_input) for v in videos])
    floats = torch.cat([float_input(v, modality, depth_bits, depth_input) for v in videos])
    as_trained = floats.contiguous(memory_format=torch.channels_last)  # the training loop's layout
    for idx in (torch.tensor([20, 0, 6, 7, 13, 2]), torch.randperm(len(floats))[:9]):  # across videos, any order
        batch = held[idx].decode("cpu")
        assert torch.equal(batch, as_trained[idx]) and batch.stride() == as_trained[idx].stride()
        assert batch.dtype == torch.float32
    assert torch.equal(held[3:17].decode("cpu"), floats[3:17]) and torch.equal(held.decode("cpu"), floats)
    one = video_frames(videos[0], modality, depth_bits, depth_input)
    assert torch.equal(one[::3].decode("cpu"), float_input(videos[0], modality, depth_bits, depth_input)[::3])
    assert held.shape == tuple(floats.shape) and len(held[idx]) == len(idx)


@pytest.mark.parametrize("modality, stored_bytes", [("rgb", 3), ("depth", 2)])
def test_a_frame_holds_the_bytes_step_2_stored_not_float32(tmp_path, modality, stored_bytes):
    videos_csv, segment_dir = segmented_data_set(tmp_path, {"pant": [1, 2], "towel": [1, 2]}, side=32)
    data = load_videos(videos_csv, segment_dir, modality, depth_input="garment", fold=1, val_garments=0)
    frames = data.inputs["pant_1_move1"]
    channels = 3 if modality == "rgb" else 1
    assert frames.nbytes_per_frame == stored_bytes * 32 * 32  # float32 held 4 * channels * 32 * 32
    x, _, _ = data.frames(("shape",))  # every video of the split: the videos' own files, nothing copied together
    assert all(isinstance(s, StoredFrames) for s in x.sources) and len(x.sources) == len(data.videos)
    assert x.decode("cpu").element_size() * x.decode("cpu")[0].numel() == 4 * channels * 32 * 32  # float per batch
    seg = load_segmented(segment_dir / "pant_1_move1.npz")
    assert torch.equal(frames.decode("cpu"), float_input(seg, modality, 16, "garment"))


def test_step_2s_files_are_read_per_frame_never_written_and_a_cut_file_is_named(tmp_path):
    _, segment_dir = segmented_data_set(tmp_path, {"pant": [1]})
    path = segment_dir / "pant_1_move1.npz"
    before = path.read_bytes()
    stored = stored_segmented(path)
    assert isinstance(stored["rgb"], StoredFrames) and isinstance(stored["depth"], StoredFrames)
    read = load_segmented(path)
    assert all(np.array_equal(stored[k].array(), read[k]) and stored[k].dtype == read[k].dtype for k in read)
    picked = np.array([4, 0, 4, len(read["rgb"]) - 1])
    assert np.array_equal(stored["rgb"].read(picked), read["rgb"][picked])
    widened = np.zeros((2, *read["depth"].shape[1:]), np.int32)  # into another dtype: 8- and 16-bit files together
    assert np.array_equal(stored["depth"].read([1, 2], widened, [1, 0]), read["depth"][[2, 1]])
    with pytest.raises(IndexError, match="pant_1_move1.npz"):
        stored["rgb"].read([len(read["rgb"])])
    assert path.read_bytes() == before
    compressed = tmp_path / "compressed.npz"
    np.savez_compressed(compressed, **read)
    held = stored_segmented(compressed)
    assert all(np.array_equal(held[k].array(), read[k]) for k in read)
    path.write_bytes(before[: len(before) // 2])
    with pytest.raises(CpdynError, match=r"pant_1_move1.npz cannot be read as a segmented video.*dvc repro -f segment"):
        stored_segmented(path)


def test_a_file_cut_after_it_was_opened_is_named_when_its_frames_are_read(tmp_path):
    _, segment_dir = segmented_data_set(tmp_path, {"pant": [1]})
    path = segment_dir / "pant_1_move1.npz"
    stored = stored_segmented(path)
    path.write_bytes(path.read_bytes()[: stored["rgb"].offset + stored["rgb"].frame_bytes])
    assert len(stored["rgb"].read([0])) == 1
    with pytest.raises(CpdynError, match=r"pant_1_move1.npz ends before frame 1 .*dvc repro -f segment"):
        stored["rgb"].read([1])
