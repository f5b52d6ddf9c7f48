"""ROS bags written here with rosbags' writer replay like the image folder (same commands)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _replaytools import read_rows, summary, vservo

T0_NS = 1_700_000_000 * 10**9
DT_NS = 50_000_000


def _camera():
    from _replaytools import SAMPLE

    from vservo.vision import load_camera

    return load_camera(SAMPLE / "camera.yaml")


def _stamp(ts, ns, ros1):
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    t = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    return Header(seq=0, stamp=t, frame_id="camera") if ros1 else Header(stamp=t, frame_id="camera")


def _image_msg(ts, rgb, ns, encoding, ros1):
    Image = ts.types["sensor_msgs/msg/Image"]
    if encoding == "bgr8":
        arr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    elif encoding == "rgba8":
        arr = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    else:
        arr = rgb
    h, w = arr.shape[:2]
    return Image(
        header=_stamp(ts, ns, ros1),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=arr.strides[0],
        data=np.ascontiguousarray(arr).ravel(),
    )


def _compressed_msg(ts, rgb, ns):
    Msg = ts.types["sensor_msgs/msg/CompressedImage"]
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return Msg(header=_stamp(ts, ns, False), format="png", data=buf.ravel())


def _info_msg(ts, cam, ns, ros1):
    CI = ts.types["sensor_msgs/msg/CameraInfo"]
    RoI = ts.types["sensor_msgs/msg/RegionOfInterest"]
    P = np.hstack([cam.K, np.zeros((3, 1))]).ravel()
    fields = (
        dict(D=np.zeros(5), K=cam.K.ravel(), R=np.eye(3).ravel(), P=P)
        if ros1
        else dict(d=np.zeros(5), k=cam.K.ravel(), r=np.eye(3).ravel(), p=P)
    )
    return CI(
        header=_stamp(ts, ns, ros1),
        height=cam.height,
        width=cam.width,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=RoI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        **fields,
    )


def write_ros1(path, frames, encoding="rgb8", extra_topics=()):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        ci = w.add_connection("/camera/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        im = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        others = [w.add_connection(t, "sensor_msgs/msg/Image", typestore=ts) for t in extra_topics]
        w.write(ci, T0_NS, ts.serialize_ros1(_info_msg(ts, _camera(), T0_NS, True), "sensor_msgs/msg/CameraInfo"))
        for j, rgb in enumerate(frames):
            ns = T0_NS + j * DT_NS
            w.write(im, ns, ts.serialize_ros1(_image_msg(ts, rgb, ns, encoding, True), "sensor_msgs/msg/Image"))
            for c in others:  # a distractor: a black image
                w.write(
                    c,
                    ns,
                    ts.serialize_ros1(_image_msg(ts, np.zeros_like(rgb), ns, "rgb8", True), "sensor_msgs/msg/Image"),
                )
    return path


def write_ros2(path, frames, compressed=False, storage="sqlite3", camera_info=True):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        if camera_info:
            ci = w.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
            w.write(ci, T0_NS, ts.serialize_cdr(_info_msg(ts, _camera(), T0_NS, False), "sensor_msgs/msg/CameraInfo"))
        typ = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        im = w.add_connection("/cam/image" + ("/compressed" if compressed else ""), typ, typestore=ts)
        for j, rgb in enumerate(frames):
            ns = T0_NS + j * DT_NS
            msg = _compressed_msg(ts, rgb, ns) if compressed else _image_msg(ts, rgb, ns, "bgr8", False)
            w.write(im, ns, ts.serialize_cdr(msg, typ))
    return path


def _replay_bag(bag, out, sample, *extra):
    rc, _, err = vservo(
        "replay",
        bag,
        "--reference",
        sample / "reference.png",
        "--config",
        sample / "config.toml",
        "--out",
        out,
        "--no-video",
        "--no-plots",
        "--json",
        *extra,
    )
    assert rc == 0, err
    return read_rows(out / "log.csv")


def _same_commands(rows, base):
    assert len(rows) == len(base) == 12
    assert [r["status"] for r in rows] == [r["status"] for r in base] == ["ok"] * 12
    assert [r["v"] for r in rows] == [r["v"] for r in base]
    assert [r["omega"] for r in rows] == [r["omega"] for r in base]
    assert [r["wy"] for r in rows] == [r["wy"] for r in base]


def test_ros1_bag_with_image_and_camera_info_replays_like_the_folder(tmp_path, sample, sample_frames, folder_replay):
    bag = write_ros1(tmp_path / "run.bag", sample_frames)
    rows = _replay_bag(bag, tmp_path / "r", sample)  # no --camera: CameraInfo from the bag
    _same_commands(rows, read_rows(folder_replay / "log.csv"))
    s = summary(tmp_path / "r")
    assert s["camera_from"] == "CameraInfo /camera/camera_info"
    assert s["input"]["topic"] == "/camera/image_raw"
    np.testing.assert_allclose([float(r["t"]) for r in rows], np.arange(12) * 0.05, atol=1e-9)
    assert rows[1]["source"] == "1700000000.050000000"


@pytest.mark.parametrize("storage, compressed", [("mcap", False), ("sqlite3", True)])
def test_ros2_bag_replays_like_the_folder(tmp_path, sample, sample_frames, folder_replay, storage, compressed):
    bag = write_ros2(tmp_path / "bag2", sample_frames, compressed=compressed, storage=storage)
    rows = _replay_bag(bag, tmp_path / "r", sample)
    _same_commands(rows, read_rows(folder_replay / "log.csv"))
    # the storage file itself is read too
    store = next(bag.glob("*.mcap" if storage == "mcap" else "*.db3"))
    rows2 = _replay_bag(store, tmp_path / "r2", sample, "--camera", sample / "camera.yaml")
    _same_commands(rows2, rows)


def test_topic_is_chosen_by_option_and_bad_topics_are_exit_2(tmp_path, sample, sample_frames, folder_replay):
    bag = write_ros1(tmp_path / "two.bag", sample_frames[:12], extra_topics=("/aaa/image",))
    rows = _replay_bag(bag, tmp_path / "r", sample, "--topic", "/camera/image_raw")
    _same_commands(rows, read_rows(folder_replay / "log.csv"))
    rows = _replay_bag(bag, tmp_path / "r2", sample, "--topic", "/aaa/image")  # black frames
    assert {r["status"] for r in rows} == {"lost"}
    rc, _, err = vservo(
        "replay",
        bag,
        "--reference",
        sample / "reference.png",
        "--config",
        sample / "config.toml",
        "--out",
        tmp_path / "r3",
        "--topic",
        "/nope",
        "--json",
    )
    assert rc == 2 and "--topic" in err and "/camera/image_raw" in err and "Traceback" not in err
    assert not (tmp_path / "r3").exists()  # nothing written for bad input


def test_bag_without_camera_info_needs_camera_and_bag_without_images_is_exit_2(tmp_path, sample, sample_frames):
    bag = write_ros2(tmp_path / "noinfo", sample_frames[:3], camera_info=False)
    rc, _, err = vservo("replay", bag, "--reference", sample / "reference.png", "--out", tmp_path / "r", "--json")
    assert rc == 2 and "--camera" in err and "Traceback" not in err
    rows = _replay_bag(bag, tmp_path / "r", sample, "--camera", sample / "camera.yaml")
    assert len(rows) == 3

    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(tmp_path / "empty", version=9) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(c, T0_NS, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    rc, _, err = vservo(
        "replay",
        tmp_path / "empty",
        "--reference",
        sample / "reference.png",
        "--camera",
        sample / "camera.yaml",
        "--out",
        tmp_path / "r2",
        "--json",
    )
    assert rc == 2 and "no sensor_msgs/Image" in err and "/chatter" in err and err.count("\n") == 1


def test_decode_image_message_encodings_and_padding():
    from rosbags.typesys import Stores, get_typestore

    from vservo.vision import decode_image_message

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image = ts.types["sensor_msgs/msg/Image"]
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    hdr = _stamp(ts, 0, False)

    def msg(arr, enc, pad=0, big=0):
        h, w = arr.shape[:2]
        rows = arr.reshape(h, -1).view(np.uint8)
        rows = np.hstack([rows, np.zeros((h, pad), np.uint8)])
        return Image(
            header=hdr, height=h, width=w, encoding=enc, is_bigendian=big, step=rows.shape[1], data=rows.ravel()
        )

    for enc, arr in (
        ("rgb8", rgb),
        ("bgr8", rgb[:, :, ::-1]),
        ("rgba8", np.dstack([rgb, np.zeros((5, 7), np.uint8)])),
        ("bgra8", np.dstack([rgb[:, :, ::-1], np.zeros((5, 7), np.uint8)])),
    ):
        out, err = decode_image_message(msg(np.ascontiguousarray(arr), enc, pad=3))
        assert err == "" and np.array_equal(out, rgb), enc
    grey = rgb[:, :, 0].copy()
    out, _ = decode_image_message(msg(grey, "mono8", pad=1))
    assert np.array_equal(out, np.dstack([grey] * 3))
    g16 = grey.astype(np.uint16) * 256 + 17
    out, _ = decode_image_message(msg(g16.astype(">u2"), "mono16", big=1))
    assert np.array_equal(out[:, :, 0], grey)
    out, _ = decode_image_message(msg(g16.astype("<u2"), "16UC1"))
    assert np.array_equal(out[:, :, 1], grey)
    out, err = decode_image_message(msg(rgb, "bayer_rggb8"))
    assert out is None and "not supported" in err
    bad = msg(rgb, "rgb8")
    bad = Image(header=hdr, height=5, width=7, encoding="rgb8", is_bigendian=0, step=21, data=bad.data[:50])
    out, err = decode_image_message(bad)
    assert out is None and "too short" in err


def test_camera_from_camera_info_ros1_and_ros2_fields():
    from rosbags.typesys import Stores, get_typestore

    from vservo.vision import camera_from_camera_info

    cam = _camera()
    for store, ros1 in ((Stores.ROS1_NOETIC, True), (Stores.ROS2_HUMBLE, False)):
        ts = get_typestore(store)
        got = camera_from_camera_info(_info_msg(ts, cam, 0, ros1))
        assert (got.fx, got.fy, got.cx, got.cy, got.size) == (cam.fx, cam.fy, cam.cx, cam.cy, cam.size)
        assert not got.has_distortion
