"""Shared test chains: the UR5 of Modern Robotics (Example 4.5) and a chain with a helical joint."""

import numpy as np

W1, W2, L1, L2, H1, H2 = 0.109, 0.082, 0.425, 0.392, 0.089, 0.095

UR5_SCREWS = np.array(
    [
        [0, 0, 1, 0, 0, 0],
        [0, 1, 0, -H1, 0, 0],
        [0, 1, 0, -H1, 0, L1],
        [0, 1, 0, -H1, 0, L1 + L2],
        [0, 0, -1, -W1, L1 + L2, 0],
        [0, 1, 0, H2 - H1, 0, L1 + L2],
    ],
    dtype=float,
)
UR5_HOME = np.array(
    [[-1, 0, 0, L1 + L2], [0, 0, 1, W1 + W2], [0, 1, 0, H1 - H2], [0, 0, 0, 1]], dtype=float
)


def helical_chain():
    """A 4-joint chain (revolute, helical, prismatic, revolute) built with modern_robotics."""
    import modern_robotics as mr

    rng = np.random.default_rng(42)
    axes = rng.normal(size=(4, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    points = rng.normal(size=(4, 3))
    S = np.stack(
        [
            mr.ScrewToAxis(points[0], axes[0], 0.0),
            mr.ScrewToAxis(points[1], axes[1], 0.3),
            np.concatenate([np.zeros(3), axes[2]]),
            mr.ScrewToAxis(points[3], axes[3], 0.0),
        ]
    )
    R = mr.MatrixExp3(mr.VecToso3(rng.normal(size=3)))
    M = mr.RpToTrans(R, rng.normal(size=3))
    return S, M, axes, points
