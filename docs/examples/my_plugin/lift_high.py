"""`mylab/LiftHigh`: robosuite's Lift scene with a harder goal, as a task of your own (README,
"Adding a task"). A task is a class: the simulator adapter does the work, the class says what differs."""

from __future__ import annotations

from tasks.robosuite.tasks import Lift


class LiftHigh(Lift):
    name = "mylab/LiftHigh"  # the name suites use; it must equal the entry point's name
    instruction = "lift the red cube 10 cm off the table"
    version = 1  # bump when a change makes episodes end otherwise: it is part of every unit id

    def success(self) -> bool:
        env = self.env
        table_z = env.model.mujoco_arena.table_offset[2]
        return bool(env.sim.data.body_xpos[env.cube_body_id][2] > table_z + 0.10)
