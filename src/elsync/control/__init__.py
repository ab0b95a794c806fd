"""Leader tracking controllers and the reference trajectories they follow."""

from elsync.control.leader import computed_torque, path_reference, sine_reference

__all__ = ["computed_torque", "path_reference", "sine_reference"]
