"""Calibrating a bench with the bench itself: camera intrinsics, the gripper camera's mount on the tool
(hand-eye), and the reference pixel. Each procedure runs on a physical arm or on its emulated twin, where
the truth is known."""
