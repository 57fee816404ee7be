"""A PyBullet physics client with the robot's workspace: the floor plane and the table box.

World frame: z up; the table top is the plane z = 0 and the robot base stands on it at the origin,
facing +x. The table spans x in [-0.25, 0.95] m and y in [-0.75, 0.75] m; the floor is the plane
z = -``TABLE_HEIGHT``. Every PyBullet call names ``physicsClientId=self.client``, so several clients
live side by side in one process without touching each other.

This is robot workspace knowledge, not ground truth about objects: the simulator's ``World`` adds
procedural objects on top of it, and the motion planner's planning scene adds obstacles built from
perceived point clouds.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pybullet as p
import pybullet_data

from nodtamp.errors import InvalidInputError

__all__ = ["TABLE_HEIGHT", "PhysicsClient"]

TABLE_HEIGHT = 0.7
TABLE_X = (-0.25, 0.95)
TABLE_Y = (-0.75, 0.75)
TABLE_FRICTION = 0.8


class PhysicsClient:
    """One PyBullet physics client with a floor and a table.

    Args:
        gui: open the PyBullet GUI (only one GUI client per process) instead of ``p.DIRECT``.
        time_step: physics time step in seconds (default 1/240).
        solver_iterations: constraint solver iterations per step (more = stiffer contacts and grasps).

    Attributes:
        client: the PyBullet physics client id (pass it to every PyBullet call).
        floor_id, table_id: body ids of the floor plane and the table box.
    """

    def __init__(self, gui: bool = False, time_step: float = 1.0 / 240.0, solver_iterations: int = 150):
        if not (0 < time_step <= 0.01):
            raise InvalidInputError("time_step", time_step, "a physics step in (0, 0.01] seconds")
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("PyBullet could not connect (a GUI client may already exist in this process)")
        self.gui = gui
        self.time_step = float(time_step)
        self._closed = False
        self._steps = 0
        c = self.client
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.time_step, numSolverIterations=solver_iterations, physicsClientId=c
        )
        if gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        self.floor_id = p.loadURDF("plane.urdf", [0.0, 0.0, -TABLE_HEIGHT], physicsClientId=c)
        half = [(TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2, TABLE_HEIGHT / 2]
        centre = [(TABLE_X[1] + TABLE_X[0]) / 2, (TABLE_Y[1] + TABLE_Y[0]) / 2, -TABLE_HEIGHT / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.82, 0.76, 0.66, 1.0], physicsClientId=c)
        self.table_id = p.createMultiBody(0.0, col, vis, centre, physicsClientId=c)
        for body in (self.floor_id, self.table_id):
            p.changeDynamics(body, -1, lateralFriction=TABLE_FRICTION, restitution=0.0, physicsClientId=c)

    # ----------------------------------------------------------------------------------------- lifetime

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if not self._closed:
            with contextlib.suppress(p.error):
                p.disconnect(physicsClientId=self.client)
            self._closed = True

    def __enter__(self) -> PhysicsClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort at interpreter shutdown
        with contextlib.suppress(Exception):
            self.close()

    # ----------------------------------------------------------------------------------------- stepping

    @property
    def time_s(self) -> float:
        """Simulated seconds since creation."""
        return self._steps * self.time_step

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` time steps."""
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self.client)
        self._steps += int(n)

    @contextlib.contextmanager
    def saved_state(self) -> Iterator[None]:
        """Restore the full physics state (poses, velocities, joint states) on exit."""
        state = p.saveState(physicsClientId=self.client)
        try:
            yield
        finally:
            p.restoreState(stateId=state, physicsClientId=self.client)
            p.removeState(state, physicsClientId=self.client)
