"""Issue 45, items 4 and 5: silent corruption is caught on read (a video's recorded SHA-256,
info.json's total_frames, each episode's frame_index), and the writer never writes or
deletes through a link that leads out of the dataset."""
import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from intentionvla.core.atomic import write_parquet
from intentionvla.core.video import decode_video
from intentionvla.data.lerobot_v3 import LeRobotV3Dataset, LeRobotV3Writer


def image_shape(episode: dict) -> tuple[int, int]:
    return episode["videos"]["front"].shape[1:3]


def flip_inside_the_picture_data(mp4) -> None:
    """XOR 8 bytes in the middle of the mdat box: the file still decodes, to other pixels."""
    data = bytearray(mp4.read_bytes())
    at = data.index(b"mdat")
    middle = at + 4 + int.from_bytes(data[at - 4 : at], "big") // 2
    for i in range(middle, middle + 8):
        data[i] ^= 0x55
    mp4.write_bytes(bytes(data))


def test_a_video_with_flipped_bits_is_refused_not_decoded_smeared(tmp_path, write_dataset):
    root = tmp_path / "ds"
    write_dataset(root, [0], lengths={0: 24})
    mp4 = next(root.glob("videos/*/chunk-000/file-000.mp4"))
    clean = LeRobotV3Dataset(root).episode_video(0, "front")
    flip_inside_the_picture_data(mp4)
    smeared, _ = decode_video(mp4)  # what the reader returned before: no error, other pixels
    assert len(smeared) == 24 and np.abs(smeared.astype(int) - clean.astype(int)).max() > 0
    with pytest.raises(ValueError, match="SHA-256 differs from the one recorded when episode 0 was written"):
        LeRobotV3Dataset(root).episode_video(0, "front")
    with pytest.raises(ValueError, match="video is corrupt"):
        LeRobotV3Dataset(root).frame(0, 3)


def test_the_checksum_is_read_once_per_file(tmp_path, write_dataset):
    root = tmp_path / "ds"
    write_dataset(root, [0, 1])
    ds = LeRobotV3Dataset(root)
    for e in (0, 1, 0, 1):  # each switch decodes the episode again; each file hashes once
        ds.episode_video(e, "front")
    assert len(ds._verified) == 2


def test_total_frames_larger_than_the_data_is_refused(tmp_path, write_dataset):
    root = tmp_path / "ds"
    write_dataset(root, [0, 1], lengths={0: 9, 1: 12})
    info = json.loads((root / "meta/info.json").read_text())
    (root / "meta/info.json").write_text(json.dumps({**info, "total_frames": 50}))
    with pytest.raises(ValueError, match="info.json says total_frames 50, its 2 episodes hold 21 frames"):
        LeRobotV3Dataset(root)


def test_a_duplicated_frame_index_is_refused(tmp_path, write_dataset):
    root = tmp_path / "ds"
    write_dataset(root, [0], lengths={0: 9})
    path = root / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    index = table["frame_index"].to_pylist()
    index[4] = 3  # 0 1 2 3 3 5 ...: same count, same min/max, valid page checksums
    column = table.schema.get_field_index("frame_index")
    write_parquet(path, table.set_column(column, "frame_index", pa.array(index, table.schema.field(column).type)))
    with pytest.raises(ValueError, match="episode 0: frame_index 3 appears 2 times, expected each of 0..8 once"):
        LeRobotV3Dataset(root).episode_frames(0)


def test_the_recorder_never_writes_through_a_link_out_of_the_dataset(tmp_path, make_episode):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    root = tmp_path / "ds"
    (root / "data").mkdir(parents=True)
    (root / "data" / "chunk-000").symlink_to(elsewhere, target_is_directory=True)
    ep = make_episode(0)
    with LeRobotV3Writer(root, fps=10, cameras=("front",), image_shape=image_shape(ep)) as writer:
        with pytest.raises(ValueError, match=r"refusing to write data/chunk-000/file-000.parquet .* is a link to "
                                             r".*elsewhere, outside the dataset"):
            writer.add_episode(ep["frames"], ep["videos"], ep["meta"])
        assert writer.num_episodes == 0
    assert list(elsewhere.iterdir()) == []
    assert not (root / "meta" / "tasks.parquet").exists()  # refused before anything was written


def test_resume_never_deletes_through_a_link(tmp_path, write_dataset, make_episode):
    root = tmp_path / "ds"
    write_dataset(root, [0])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "file-007.parquet").write_text("someone else's")  # looks like an uncommitted episode's
    (root / "data" / "chunk-001").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(ValueError, match="is a link to .*outside the dataset"):
        LeRobotV3Writer(root, fps=10, cameras=("front",), image_shape=image_shape(make_episode(0)))
    assert (elsewhere / "file-007.parquet").read_text() == "someone else's"


def test_links_inside_the_dataset_are_fine(tmp_path, write_dataset):
    root = tmp_path / "ds"
    (root / "store").mkdir(parents=True)
    (root / "data").mkdir()
    (root / "data" / "chunk-000").symlink_to(root / "store", target_is_directory=True)
    write_dataset(root, [0])
    assert (root / "store" / "file-000.parquet").is_file() and LeRobotV3Dataset(root).episode_frames(0)


def test_the_content_fingerprint_follows_the_content_not_the_place(tmp_path, write_dataset):
    from intentionvla.data.lerobot_v3 import content_fingerprint

    root = tmp_path / "ds"
    write_dataset(root, [0, 1])
    before = content_fingerprint(root)
    moved = shutil.copytree(root, tmp_path / "moved")
    assert content_fingerprint(moved) == before
    table = pq.read_table(moved / "data/chunk-000/file-001.parquet")
    write_parquet(moved / "data/chunk-000/file-001.parquet", table.slice(0, table.num_rows - 1))
    assert content_fingerprint(moved) != before
