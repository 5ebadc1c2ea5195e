"""The SimPy processes of a run: the drive clock, the robot's body and life, the music
player, the sensors and the people's comings and goings; the only home of SimPy internals
(:mod:`.simpy_fast`)."""
