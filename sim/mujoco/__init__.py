"""The MuJoCo world. Importing this package selects the headless GL backend (see `gl`) before
mujoco itself is imported; import `sim.mujoco` before `mujoco` in any process that renders."""

from sim.mujoco import gl  # noqa: F401
