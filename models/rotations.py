r"""Rotation algebra of the test-mass attitude: Euler angles, matrices, quaternions (paper Sec. II).

Frames
------
* **Body frame**: origin at the test-mass (TM) mass centre, axes along the principal axes
  with moments :math:`I_1 \le I_2 \le I_3` [kg m^2]; :math:`I_1 = I_2` is the symmetric body
  of paper Sec. III (symmetric about :math:`I_3`).
* **Inertial frame**: origin at the TM mass centre, :math:`Z` along the conserved angular
  momentum :math:`\mathbf L` (paper Sec. II, Fig. 2b).

Attitude
--------
* Quaternions are scalar-first ``[w, x, y, z]`` and map body to inertial components,
  :math:`v_\mathrm{inertial} = R(q)\, v_\mathrm{body}`; the kinematics are
  :math:`\dot q = \tfrac12\, q \otimes (0, \boldsymbol\omega_\mathrm{body})`.
* The paper's Euler angles -- polhode phase :math:`\phi_p`, polhode angle :math:`\theta_p`,
  precession phase :math:`\psi_p` (Sec. II) -- are *passive* frame rotations: the inertial
  axes are obtained from the body axes by turning the frame by :math:`\phi_p` about
  :math:`I_3`, then by :math:`\theta_p` about the new :math:`y` axis, then by :math:`\psi_p`
  about the new :math:`z` axis.  Hence

  .. math:: R_{\mathrm{body}\to\mathrm{inertial}}
            = R_z(-\psi_p)\, R_y(-\theta_p)\, R_z(-\phi_p),

  with :math:`R_z, R_y` the ordinary active rotation matrices.  This is the convention for
  which the paper's Eq. 9 agrees with the standard Wigner D matrix,
  :math:`Y_{lm}(R^{-1}\mathbf r) = \sum_n Y_{ln}(\mathbf r)\, D^l_{nm}(R)`,
  :math:`D^l_{nm}(\alpha,\beta,\gamma) = e^{-in\alpha} d^l_{nm}(\beta) e^{-im\gamma}`, with
  :math:`(\alpha, \beta, \gamma) = (-\psi_p, -\theta_p, -\phi_p)`.  :math:`I_3` is at the
  angle :math:`\theta_p` from :math:`\mathbf L`, whose body-frame direction is
  :math:`(\sin\theta_p\cos\phi_p, \sin\theta_p\sin\phi_p, \cos\theta_p)`.
* With :math:`\theta_p = 0` the body turns about :math:`Z` by the spin phase
  :math:`\phi_s = -(\phi_p + \psi_p)` (Sec. VI, Eq. 19).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .validation import InputShapeError, fail, real_array

__all__ = [
    "euler_from_rotation",
    "quaternion_product",
    "quaternion_to_rotation",
    "rotation_from_euler",
    "rotation_to_quaternion",
]  # fmt: skip

FloatArray = NDArray[np.float64]


def _wrap(angle: FloatArray) -> FloatArray:
    """Wrap angles to [-pi, pi) [rad]."""
    return np.remainder(angle + np.pi, 2.0 * np.pi) - np.pi


def _stack_rows(rows: tuple[tuple[ArrayLike, ...], ...]) -> FloatArray:
    """Matrices (..., n_rows, n_cols) from rows of broadcast-compatible entries."""
    flat = np.broadcast_arrays(*(entry for row in rows for entry in row))
    return np.stack(flat, axis=-1).reshape(flat[0].shape + (len(rows), len(rows[0])))



def rotation_from_euler(phi_p: ArrayLike, theta_p: ArrayLike, psi_p: ArrayLike) -> FloatArray:
    """Body-to-inertial matrix ``R = Rz(-psi_p) Ry(-theta_p) Rz(-phi_p)`` (Sec. II).

    Parameters
    ----------
    phi_p, theta_p, psi_p : array_like
        Polhode phase, polhode angle and precession phase [rad]; broadcast together.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R`` with ``v_inertial = R @ v_body`` (passive angles, see the module notes).
    """
    ca, sa = np.cos(psi_p), -np.sin(psi_p)
    cb, sb = np.cos(theta_p), -np.sin(theta_p)
    cc, sc = np.cos(phi_p), -np.sin(phi_p)
    return _stack_rows((
        (ca * cb * cc - sa * sc, -ca * cb * sc - sa * cc, ca * sb),
        (sa * cb * cc + ca * sc, -sa * cb * sc + ca * cc, sa * sb),
        (-sb * cc, sb * sc, cb),
    ))  # fmt: skip


def _matrices(rotation: ArrayLike) -> FloatArray:
    r = real_array("rotation", rotation)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        fail("rotation", "shape (..., 3, 3)", f"shape {r.shape}", InputShapeError, shown=True)
    err = np.abs(r @ np.swapaxes(r, -1, -2) - np.eye(3)).max(initial=0.0)
    if err > 1e-6:
        fail("rotation", "orthonormal matrices (|R R^T - 1| <= 1e-6)", f"{err:.3g}", shown=True)
    return r


def euler_from_rotation(rotation: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The paper's Euler angles of a body-to-inertial rotation matrix (Sec. II).

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)
        Orthonormal ``R`` with ``v_inertial = R @ v_body``.

    Returns
    -------
    phi_p, theta_p, psi_p : ndarray, shape (...)
        ``phi_p``, ``psi_p`` in ``[-pi, pi)`` and ``theta_p`` in ``[0, pi]`` [rad].

    Raises
    ------
    ValueError
        If `rotation` is not finite, orthonormal matrices of shape (..., 3, 3).

    Notes
    -----
    ``phi_p = atan2(R32, R31)`` is the azimuth of ``L`` in the body frame (0 when
    ``sin theta_p = 0``).  Near ``theta_p = 0`` only ``phi_p + psi_p`` is defined; it comes
    from the well-conditioned ``atan2(R21 - R12, R11 + R22) = -(phi_p + psi_p)``, so the
    spin phase (Sec. VI) keeps full precision and :func:`rotation_from_euler` of the result
    gives back `rotation` to rounding for every ``theta_p``.  Near ``theta_p = pi`` the
    difference ``atan2(-(R12 + R21), R22 - R11) = phi_p - psi_p`` is used likewise.
    """
    r = _matrices(rotation)
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = np.moveaxis(r, (-2, -1), (0, 1))
    theta = np.arctan2(0.5 * (np.hypot(r31, r32) + np.hypot(r13, r23)), r33)
    has_azimuth = np.hypot(r31, r32) > 0.0
    phi = np.where(has_azimuth, np.arctan2(r32, np.where(has_azimuth, r31, 1.0)), 0.0)
    psi = np.where(
        r33 >= 0.0,
        -np.arctan2(r21 - r12, r11 + r22) - phi,
        phi - np.arctan2(-(r12 + r21), r22 - r11),
    )
    return phi[()], theta, _wrap(psi)[()]


def _quaternions(q: ArrayLike, name: str = "q") -> FloatArray:
    out = real_array(name, q)
    if out.ndim < 1 or out.shape[-1] != 4:
        fail(name, "shape (..., 4)", f"shape {out.shape}", InputShapeError, shown=True)
    if np.any(np.einsum("...i,...i->...", out, out) == 0.0):
        fail(name, "non-zero quaternions (scalar-first [w, x, y, z])", out)
    return out


def quaternion_to_rotation(q: ArrayLike) -> FloatArray:
    """Rotation matrices ``R(q)`` of scalar-first quaternions ``[w, x, y, z]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Body-to-inertial quaternions; non-unit ones are normalised (homogeneous form).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R`` with ``R @ v_body = v_inertial``, the vector part of ``q (0, v_body) q*``.
    """
    w, x, y, z = np.moveaxis(_quaternions(q), -1, 0)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return _stack_rows((
        (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
    ))  # fmt: skip


def rotation_to_quaternion(rotation: ArrayLike) -> FloatArray:
    """Unit quaternions ``[w, x, y, z]`` with ``w >= 0`` of rotation matrices.

    Parameters
    ----------
    rotation : array_like, shape (..., 3, 3)
        Orthonormal body-to-inertial matrices.

    Returns
    -------
    ndarray, shape (..., 4)
        ``q`` with ``quaternion_to_rotation(q) == rotation`` to rounding.

    Notes
    -----
    Shepperd's method: candidate ``i`` is ``4 q_i q``; the one with the largest ``4 q_i^2``
    (from the trace and the diagonal) is normalised, so nothing small is divided by.
    """
    r = _matrices(rotation)
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = np.moveaxis(r, (-2, -1), (0, 1))
    candidates = _stack_rows((
        (1.0 + r11 + r22 + r33, r32 - r23, r13 - r31, r21 - r12),
        (r32 - r23, 1.0 + r11 - r22 - r33, r12 + r21, r13 + r31),
        (r13 - r31, r12 + r21, 1.0 - r11 + r22 - r33, r23 + r32),
        (r21 - r12, r13 + r31, r23 + r32, 1.0 - r11 - r22 + r33),
    ))  # fmt: skip
    pick = np.argmax(np.stack([r11 + r22 + r33, r11, r22, r33], axis=-1), axis=-1)
    q = np.take_along_axis(candidates, pick[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quaternion_product(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product ``a (x) b`` of scalar-first quaternions.

    Parameters
    ----------
    a, b : ndarray, shape (..., 4)
        Quaternions ``[w, x, y, z]``, broadcast together (not checked: an inner-loop helper).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)  # fmt: skip

