r"""Runs as ROS 2 bags: ``run.mcap`` (MCAP storage), written with rosbags' own writer.

rosbags (a dependency already, pure Python) writes MCAP ROS 2 bags since 0.9.16 (checked in the
installed 0.11.9: ``rosbags.rosbag2.StoragePlugin.MCAP``); no other package is needed. Its
writer makes a bag *folder*; the run keeps only the self-contained ``.mcap`` file (schemas
included), as ``run.mcap``, which rosbags' ``AnyReader``, Foxglove and ``ros2 bag`` read.

Topics (stamps: the run's time ``t`` [s] as nanoseconds from 0):

==================================== ================================ =======================================
topic                                type                             what
==================================== ================================ =======================================
``/camera/image_raw``                ``sensor_msgs/msg/Image`` rgb8   servo-phase frames, lossless (the frames
                                                                      ``vservo replay`` picks by default and
                                                                      reproduces bit for bit)
``/camera/approach/image/compressed`` ``sensor_msgs/msg/CompressedImage`` approach-phase frames (PNG, lossless)
``/camera/camera_info``              ``sensor_msgs/msg/CameraInfo``   the calibration, with every frame
``/cmd_vel``                         ``geometry_msgs/msg/Twist``      the command (v, omega)
``/vservo/phase``, ``/vservo/status`` ``std_msgs/msg/String``         phase (approach, servo), step status
``/odom``, ``/tf``                   ``nav_msgs/msg/Odometry``,       the simulated robot's pose (teach only):
                                     ``tf2_msgs/msg/TFMessage``       ``odom`` -> ``base_link``
==================================== ================================ =======================================

The servo-phase frames are raw images because ``replay`` picks a bag's raw image topic first:
replaying ``run.mcap`` with the run's ``config.toml`` gives the servo phase's commands without
choosing a topic (the approach frames come before the handoff and would change the servo state).
"""

from __future__ import annotations

import contextlib
import math
import shutil
from pathlib import Path

import cv2
import numpy as np

from vservo.vision import Camera

__all__ = ["BAG_TOPICS", "RunBag"]

BAG_TOPICS = {
    "servo_image": ("/camera/image_raw", "sensor_msgs/msg/Image"),
    "approach_image": ("/camera/approach/image/compressed", "sensor_msgs/msg/CompressedImage"),
    "camera_info": ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
    "cmd_vel": ("/cmd_vel", "geometry_msgs/msg/Twist"),
    "phase": ("/vservo/phase", "std_msgs/msg/String"),
    "status": ("/vservo/status", "std_msgs/msg/String"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
}


def _ns(t: float) -> int:
    return max(int(round(float(t) * 1e9)), 0) if math.isfinite(t) else 0


class RunBag:
    """Writes one run's bag to ``path`` (``run.mcap``); :meth:`close` finishes the file.

    Parameters
    ----------
    path : Path
        The ``.mcap`` file to write (refused if it exists).
    camera : Camera
        The camera's calibration (CameraInfo).
    """

    def __init__(self, path, camera: Camera):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if self.path.exists():
            raise ValueError(f"--bag: {self.path} exists (a run folder's bag is never overwritten)")
        self._dir = self.path.with_name(f".{self.path.stem}.bagdir")
        if self._dir.exists():
            shutil.rmtree(self._dir)
        self.ts = get_typestore(Stores.ROS2_HUMBLE)
        self.camera = camera
        self._w = Writer(self._dir, version=9, storage_plugin=StoragePlugin.MCAP)
        self._w.open()
        self._conn: dict = {}
        self.messages = 0
        self._closed = False

    # ------------------------------------------------------------------ helpers
    def _write(self, key: str, t: float, msg) -> None:
        topic, typ = BAG_TOPICS[key]
        if key not in self._conn:
            self._conn[key] = self._w.add_connection(topic, typ, typestore=self.ts)
        self._w.write(self._conn[key], _ns(t), self.ts.serialize_cdr(msg, typ))
        self.messages += 1

    def _header(self, t: float, frame_id: str):
        T = self.ts.types
        ns = _ns(t)
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame_id
        )

    # ------------------------------------------------------------------ messages
    def frame(self, t: float, rgb: np.ndarray, phase: str) -> None:
        """A camera frame (RGB uint8) and the camera_info; servo frames raw, approach frames PNG."""
        T = self.ts.types
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        h, w = rgb.shape[:2]
        if phase == "servo":
            msg = T["sensor_msgs/msg/Image"](
                header=self._header(t, "camera"),
                height=h,
                width=w,
                encoding="rgb8",
                is_bigendian=0,
                step=w * 3,
                data=rgb.ravel(),
            )
            self._write("servo_image", t, msg)
        else:
            ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            if not ok:
                raise OSError("cannot encode a frame as PNG for the bag")
            msg = T["sensor_msgs/msg/CompressedImage"](header=self._header(t, "camera"), format="png", data=buf.ravel())
            self._write("approach_image", t, msg)
        self._camera_info(t)

    def _camera_info(self, t: float) -> None:
        T = self.ts.types
        cam = self.camera
        d = np.array(cam.dist if cam.dist else (0.0,) * 5, float)
        P = np.hstack([cam.K, np.zeros((3, 1))]).ravel()
        msg = T["sensor_msgs/msg/CameraInfo"](
            header=self._header(t, "camera"),
            height=cam.height,
            width=cam.width,
            distortion_model="plumb_bob",
            d=d,
            k=cam.K.ravel().astype(float),
            r=np.eye(3).ravel(),
            p=P.astype(float),
            binning_x=0,
            binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        )
        self._write("camera_info", t, msg)

    def command(self, t: float, v: float, omega: float) -> None:
        """``/cmd_vel``: linear.x = v [m/s], angular.z = omega [rad/s]."""
        T = self.ts.types
        V3 = T["geometry_msgs/msg/Vector3"]
        msg = T["geometry_msgs/msg/Twist"](
            linear=V3(x=float(v), y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=float(omega))
        )
        self._write("cmd_vel", t, msg)

    def state(self, t: float, phase: str, status: str) -> None:
        """``/vservo/phase`` and ``/vservo/status`` (std_msgs/String)."""
        S = self.ts.types["std_msgs/msg/String"]
        self._write("phase", t, S(data=str(phase)))
        self._write("status", t, S(data=str(status)))

    def odometry(self, t: float, q, v: float, omega: float) -> None:
        """The robot pose ``q = (x, y, phi)`` as ``/odom`` and ``/tf`` (``odom`` -> ``base_link``)."""
        T = self.ts.types
        x, y, phi = (float(a) for a in q)
        quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(phi / 2), w=math.cos(phi / 2))
        V3 = T["geometry_msgs/msg/Vector3"]
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=quat)
        twist = T["geometry_msgs/msg/Twist"](
            linear=V3(x=float(v), y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=float(omega))
        )
        odom = T["nav_msgs/msg/Odometry"](
            header=self._header(t, "odom"),
            child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )
        self._write("odom", t, odom)
        tf = T["geometry_msgs/msg/TransformStamped"](
            header=self._header(t, "odom"),
            child_frame_id="base_link",
            transform=T["geometry_msgs/msg/Transform"](translation=V3(x=x, y=y, z=0.0), rotation=quat),
        )
        self._write("tf", t, T["tf2_msgs/msg/TFMessage"](transforms=[tf]))

    def close(self) -> Path | None:
        """Finish the bag and move its ``.mcap`` to :attr:`path` (None if nothing was written)."""
        if self._closed:
            return self.path if self.path.exists() else None
        self._closed = True
        self._w.close()
        store = next(iter(sorted(self._dir.glob("*.mcap"))), None)
        if store is not None and self.messages:
            store.replace(self.path)
        with contextlib.suppress(OSError):
            shutil.rmtree(self._dir)
        return self.path if self.path.exists() else None
