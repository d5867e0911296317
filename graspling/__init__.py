"""graspling: developmental grasp learning on a Zenoh bus."""

__version__ = "0.1.0"
