#!/usr/bin/env python3
"""Write the ROS 2 bags (MCAP storage) the depth-bag reader is tested on, with writers that are
not ours: `rosbags` (a rosbag2 folder, the layout `ros2 bag record` leaves) and the `mcap` /
`mcap-ros2-support` packages (a single .mcap, zstd or lz4 chunks, as the MCAP C++ writer of
rosbag2 compresses by default).

    pip install rosbags mcap mcap-ros2-support zstandard lz4 numpy
    python3 scripts/make_ros2_bags.py tests/fixtures/ros2

Every bag holds the same small camera (`CAMERA`) and depth frames whose millimetre value is
`depth_mm(frame, x, y)`; `src/source/rosbag.rs`'s tests compute the same function and compare
every pixel. Written once and committed; rerun it to check or rebuild the fixtures (the output
is deterministic: no wall-clock time goes into it).

| bag                           | writer            | depth  | what is special                    |
|-------------------------------|-------------------|--------|------------------------------------|
| rosbags_16uc1/                | rosbags, folder   | 16UC1  | a colour topic beside the depth    |
| mcap_zstd_32fc1.mcap          | mcap-ros2-support | 32FC1  | zstd chunks, NaN holes, metres     |
| mcap_lz4_16uc1.mcap           | mcap-ros2-support | 16UC1  | lz4 chunks                         |
| mcap_dropped_reordered.mcap   | mcap-ros2-support | 16UC1  | frame 4 never sent, 6 and 7 logged |
|                               |                   |        | in swapped order, 9 sent twice     |
"""

import sys
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as McapRos2Writer
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

WIDTH, HEIGHT = 32, 24
CAMERA = {"fx": 30.0, "fy": 31.0, "cx": 15.5, "cy": 11.5}
FRAMES = 12
RATE_HZ = 30.0
# The first frame's time, seconds since the epoch (any fixed value; a real bag's sensor time).
T0_S = 1_700_000_000
DEPTH_TOPIC = "/camera/depth/image_rect_raw"
INFO_TOPIC = "/camera/depth/camera_info"
COLOUR_TOPIC = "/camera/color/image_raw"
FRAME_ID = "camera_depth_optical_frame"

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
IMAGE = "sensor_msgs/msg/Image"
INFO = "sensor_msgs/msg/CameraInfo"


def depth_mm(frame: int, x: int, y: int) -> int:
    """The depth of pixel (x, y) of a frame, mm; 0 (no data) on one diagonal."""
    if x == y:
        return 0
    return 600 + 10 * frame + 3 * x + 7 * y


def depth_image(frame: int) -> np.ndarray:
    img = np.zeros((HEIGHT, WIDTH), dtype=np.uint16)
    for y in range(HEIGHT):
        for x in range(WIDTH):
            img[y, x] = depth_mm(frame, x, y)
    return img


def stamp(frame: int) -> tuple[int, int]:
    ns = frame * 1_000_000_000 // int(RATE_HZ)
    return T0_S + ns // 1_000_000_000, ns % 1_000_000_000


def stamp_ns(frame: int) -> int:
    sec, nanosec = stamp(frame)
    return sec * 1_000_000_000 + nanosec


def image_fields(frame: int, encoding: str) -> dict:
    img = depth_image(frame)
    if encoding == "16UC1":
        data, step = img.astype("<u2").tobytes(), WIDTH * 2
    elif encoding == "32FC1":
        m = img.astype(np.float32) / 1000.0
        m[img == 0] = np.nan
        data, step = m.astype("<f4").tobytes(), WIDTH * 4
    elif encoding == "rgb8":
        data, step = bytes(WIDTH * HEIGHT * 3), WIDTH * 3
    else:
        raise ValueError(encoding)
    sec, nanosec = stamp(frame)
    return {
        "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": FRAME_ID},
        "height": HEIGHT,
        "width": WIDTH,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": step,
        "data": data,
    }


def info_fields(frame: int) -> dict:
    sec, nanosec = stamp(frame)
    fx, fy, cx, cy = CAMERA["fx"], CAMERA["fy"], CAMERA["cx"], CAMERA["cy"]
    return {
        "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": FRAME_ID},
        "height": HEIGHT,
        "width": WIDTH,
        "distortion_model": "plumb_bob",
        "d": [0.0] * 5,
        "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def as_rosbags(typename: str, fields: dict):
    """A rosbags message object from nested dicts."""
    cls = TYPESTORE.types[typename]
    msgdef = TYPESTORE.get_msgdef(typename)
    args = {}
    for name, (kind, spec) in msgdef.fields:
        value = fields[name]
        if isinstance(value, dict):
            args[name] = as_rosbags(spec, value)
        elif name == "data":
            args[name] = np.frombuffer(value, dtype=np.uint8)
        elif isinstance(value, list):
            args[name] = np.array(value, dtype=np.float64)
        else:
            args[name] = value
    return cls(**args)


def write_rosbags_folder(path: Path) -> None:
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        depth = w.add_connection(DEPTH_TOPIC, IMAGE, typestore=TYPESTORE)
        info = w.add_connection(INFO_TOPIC, INFO, typestore=TYPESTORE)
        colour = w.add_connection(COLOUR_TOPIC, IMAGE, typestore=TYPESTORE)
        for f in range(FRAMES):
            t = stamp_ns(f)
            for conn, typename, fields in [
                (info, INFO, info_fields(f)),
                (colour, IMAGE, image_fields(f, "rgb8")),
                (depth, IMAGE, image_fields(f, "16UC1")),
            ]:
                msg = as_rosbags(typename, fields)
                w.write(conn, t, TYPESTORE.serialize_cdr(msg, typename))


def write_mcap(path: Path, compression: CompressionType, encoding: str, order: list[int]) -> None:
    image_def = TYPESTORE.generate_msgdef(IMAGE, ros_version=2)[0]
    info_def = TYPESTORE.generate_msgdef(INFO, ros_version=2)[0]
    with open(path, "wb") as out:
        # Small chunks: the frames span several, as in a real recording.
        w = McapRos2Writer(out, chunk_size=4096, compression=compression)
        image_schema = w.register_msgdef(IMAGE, image_def)
        info_schema = w.register_msgdef(INFO, info_def)
        for seq, f in enumerate(order):
            t = stamp_ns(f)
            w.write_message(INFO_TOPIC, info_schema, info_fields(f), t, t, seq)
            w.write_message(DEPTH_TOPIC, image_schema, image_fields(f, encoding), t, t, seq)
        w.finish()


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    folder = out / "rosbags_16uc1"
    if folder.exists():
        for p in sorted(folder.iterdir()):
            p.unlink()
        folder.rmdir()
    write_rosbags_folder(folder)
    every = list(range(FRAMES))
    write_mcap(out / "mcap_zstd_32fc1.mcap", CompressionType.ZSTD, "32FC1", every)
    write_mcap(out / "mcap_lz4_16uc1.mcap", CompressionType.LZ4, "16UC1", every)
    dropped = [0, 1, 2, 3, 5, 7, 6, 8, 9, 9, 10, 11]
    write_mcap(out / "mcap_dropped_reordered.mcap", CompressionType.ZSTD, "16UC1", dropped)
    for p in sorted(out.rglob("*")):
        if p.is_file():
            print(f"{p}: {p.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
