"""Leader tracking controllers and the reference trajectories they follow."""

from elsync.control.leader import computed_torque, sine_reference

__all__ = ["computed_torque", "sine_reference"]
