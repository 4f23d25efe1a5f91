"""Calibrated cameras, rigs and calibration file formats.

``Camera`` / ``CameraRig`` follow OpenCV's pinhole + 5-term distortion model with
``X_c = R X_w + t`` (see :mod:`pfmocap.cameras.camera` for the conventions);
:mod:`pfmocap.cameras.calibration` reads and writes anipose/Pose2Sim toml, HumanEva .cal,
Qualisys .qca.txt and OpenCV/EasyMocap yml. :class:`~pfmocap.cameras.arrays.CameraArrays`
(``CameraRig.arrays()``) is the stacked form the render / observe kernels take; the lens model
is written once in :mod:`pfmocap.cameras._lens`.
"""

from pfmocap.cameras.arrays import CameraArrays, as_camera_arrays
from pfmocap.cameras.calibration import (
    FORMATS,
    detect_format,
    read_calibration,
    read_calibration_toml,
    read_humaneva_cal,
    read_humaneva_folder,
    read_opencv_yml,
    read_qualisys,
    write_calibration,
    write_calibration_toml,
    write_humaneva_cal,
    write_opencv_yml,
)
from pfmocap.cameras.camera import Camera, CameraRig, look_at, rodrigues, rodrigues_to_matrix

__all__ = [
    "FORMATS",
    "Camera",
    "CameraArrays",
    "CameraRig",
    "as_camera_arrays",
    "detect_format",
    "look_at",
    "read_calibration",
    "read_calibration_toml",
    "read_humaneva_cal",
    "read_humaneva_folder",
    "read_opencv_yml",
    "read_qualisys",
    "rodrigues",
    "rodrigues_to_matrix",
    "write_calibration",
    "write_calibration_toml",
    "write_humaneva_cal",
    "write_opencv_yml",
]
