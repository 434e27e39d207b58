"""VolRay core: GPU volume ray casting with pre-integrated classification. Never imports bpy."""

from .camera import Camera, default_camera
from .errors import SettingsError, VolRayError, VolumeFormatError
from .io import open_volume
from .settings import RenderSettings
from .transfer import ControlPoint, TransferFunction, default_transfer_function
from .volume import Volume

__all__ = ["Camera", "ControlPoint", "RenderSettings", "SettingsError", "TransferFunction",
           "Volume", "VolRayError", "VolumeFormatError", "default_camera",
           "default_transfer_function", "open_volume", "Raycaster"]


def __getattr__(name: str):
    # the GL side loads moderngl: only when asked for
    if name == "Raycaster":
        from .gpu import Raycaster

        return Raycaster
    raise AttributeError(name)
