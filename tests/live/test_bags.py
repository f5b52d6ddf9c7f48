"""Runs as MCAP ROS 2 bags: a teach bag and a live bag read back by rosbags and replayed by
``vservo replay`` to the same commands, bit for bit."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _livetools import N_FRAMES, json_lines, read_rows, vservo


def _messages(path) -> dict[str, list]:
    """topic -> [(stamp_ns, message)] of a bag, read with rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for conn, stamp, raw in r.messages():
            out.setdefault(conn.topic, []).append((stamp, r.deserialize(raw, conn.msgtype)))
    return out


def _replay(bag, run_dir, out, reference=None):
    rc, _, err = vservo(
        "replay", bag, "--reference", reference or run_dir / "reference.png", "--config", run_dir / "config.toml",
        "--out", out, "--no-video", "--no-plots", "--json",
    )  # fmt: skip
    assert rc == 0, err
    return read_rows(out / "log.csv")


def test_live_bag_reads_back_and_replays_bit_for_bit(goal, short_video, replay_rows, tmp_path):
    rec = tmp_path / "live"
    rc, out, err = vservo("live", "--goal", goal, "--source", short_video, "--record", rec, "--bag")
    assert rc == 1, err
    lines = json_lines(out)[:-1]
    bag = rec / "run.mcap"
    assert json_lines(out)[-1]["summary"]["outputs"]["bag"] == str(bag)
    msgs = _messages(bag)
    assert {"/camera/image_raw", "/camera/camera_info", "/cmd_vel", "/vservo/phase", "/vservo/status"} <= set(msgs)
    cmd = msgs["/cmd_vel"]
    assert [m.linear.x for _, m in cmd] == [ln["v"] for ln in lines]
    assert [m.angular.z for _, m in cmd] == [ln["omega"] for ln in lines]
    assert [m.data for _, m in msgs["/vservo/status"]] == [ln["status"] for ln in lines]
    # the images are the video's frames, losslessly
    cap = cv2.VideoCapture(str(short_video))
    for _, m in msgs["/camera/image_raw"]:
        ok, bgr = cap.read()
        img = np.frombuffer(m.data, np.uint8).reshape(m.height, m.width, 3)
        assert ok and m.encoding == "rgb8" and np.array_equal(img, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    assert len(msgs["/camera/image_raw"]) == N_FRAMES
    rows = _replay(bag, goal, tmp_path / "r", goal / "reference.png")
    assert [float(r["v"]) for r in rows] == [ln["v"] for ln in lines[:N_FRAMES]]
    assert [float(r["omega"]) for r in rows] == [ln["omega"] for ln in lines[:N_FRAMES]]
    assert [r["v"] for r in rows] == [r["v"] for r in replay_rows]  # and = replay of the video


@pytest.mark.render
def test_teach_bag_reads_back_and_replays_the_servo_phase_bit_for_bit(tmp_path):
    run = tmp_path / "teach"
    rc, _, err = vservo(
        "teach", "--scene", "default", "--start", "1.6,0.2,-5", "--bag", "--max-steps", "12", "--no-video",
        "--out", run, "--json",
    )  # fmt: skip
    assert rc in (0, 1), err
    log = read_rows(run / "log.csv")
    servo = [r for r in log if r["phase"] == "servo"]
    n_approach = len(log) - len(servo)
    assert n_approach > 0 and len(servo) == 12
    msgs = _messages(run / "run.mcap")
    assert len(msgs["/cmd_vel"]) == len(msgs["/odom"]) == len(msgs["/tf"]) == len(log)
    assert len(msgs["/camera/approach/image/compressed"]) == n_approach
    assert len(msgs["/camera/image_raw"]) == len(msgs["/vservo/phase"]) - n_approach == 12
    assert [m.data for _, m in msgs["/vservo/phase"]] == [r["phase"] for r in log]
    # the simulated robot's true pose, as odometry and tf
    np.testing.assert_array_equal([m.pose.pose.position.x for _, m in msgs["/odom"]], [float(r["x"]) for r in log])
    tf = msgs["/tf"][-1][1].transforms[0]
    assert tf.header.frame_id == "odom" and tf.child_frame_id == "base_link"
    assert tf.transform.translation.y == float(log[-1]["y"])
    rows = _replay(run / "run.mcap", run, tmp_path / "r")
    assert [r["v"] for r in rows] == [r["v"] for r in servo]  # the strings as written: bit for bit
    assert [r["omega"] for r in rows] == [r["omega"] for r in servo]
