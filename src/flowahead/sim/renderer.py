"""RGB and metric depth from one offscreen render pass (MuJoCo's low-level API, EGL).

``mujoco.Renderer`` renders the scene twice to get colour and depth; reading both buffers
after a single ``mjr_render`` halves the cost, which dominates simulation time.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from flowahead.errors import FlowaheadError

# MuJoCo camera (x right, y up, looking along -z) to OpenCV camera (x right, y down, z forward).
MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def camera_pose(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """Camera-to-world (4, 4) in the OpenCV camera frame."""
    pose = np.eye(4)
    pose[:3, :3] = data.cam_xmat[camera_id].reshape(3, 3) @ MUJOCO_TO_OPENCV
    pose[:3, 3] = data.cam_xpos[camera_id]
    return pose


class RgbdRenderer:
    """Offscreen renderer of one fixed camera, returning RGB and z-depth together.

    Parameters
    ----------
    model : mujoco.MjModel
        Compiled model; its offscreen buffer must be at least ``width`` x ``height``.
    camera : str
        Name of the camera to render.
    width, height : int
        Image size in pixels.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.camera_id < 0:
            raise FlowaheadError(f"model has no camera '{camera}'")
        try:
            self._gl = mujoco.GLContext(self.width, self.height)
            self._gl.make_current()
        except Exception as exc:  # EGL missing: say what to install, in one line
            raise FlowaheadError(
                f"cannot create an offscreen OpenGL context (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL')}): {exc}; install libegl1 and libgl1-mesa-dri"
            ) from None
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom))
        # Shadows only when the model asks for them (shadow maps cost most of a frame);
        # no reflections or fog (they would also corrupt the depth buffer).
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = model.vis.quality.shadowsize > 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        flags[mujoco.mjtRndFlag.mjRND_FOG] = False
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._depth = np.empty((self.height, self.width), dtype=np.float32)
        extent = model.stat.extent
        near = np.float32(model.vis.map.znear * extent)
        far = np.float32(model.vis.map.zfar * extent)
        # Reverse-Z perspective: window depth d maps to eye-space z = d_coef / (d + c_coef).
        c_coef = -(far + near) / (far - near)
        d_coef = -(np.float32(2) * far * near) / (far - near)
        self._c = float(np.float32(-0.5) * c_coef - np.float32(0.5))
        self._d = float(np.float32(-0.5) * d_coef)

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Render the camera's view of ``data``.

        Returns
        -------
        image : ndarray
            (H, W, 3) uint8, row 0 at the top.
        depth : ndarray
            (H, W) float32 metric depth along the optical axis (z in the camera frame).
        """
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model,
            data,
            self._option,
            None,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, self._ctx)
        # OpenGL rows run bottom-up.
        image = self._rgb[::-1].copy()
        depth = (self._d / (self._depth[::-1].astype(np.float64) + self._c)).astype(np.float32)
        return image, depth

    def close(self) -> None:
        """Release the GL context and MuJoCo's render resources."""
        if getattr(self, "_ctx", None) is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
            self._gl.free()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL may already be gone
            pass
