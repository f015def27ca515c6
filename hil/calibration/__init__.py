"""Calibrating a bench with the bench itself: camera intrinsics, the gripper camera's mount on the tool
(hand-eye), and the reference pixel. Each procedure runs on a physical arm or on its emulated twin, where
the truth is known.

The order: `hil calibrate camera` (intrinsics), then `hil calibrate hand-eye --bench BENCH` (the mount:
the arm views the ArUco grid board of table_board.py from safe poses, hand_eye_poses.py, at reduced
speed, session.py; OpenCV's hand-eye methods compared, hand_eye.py), then `hil calibrate reference-pixel
--bench BENCH.calibrated.toml` (reference_pixel.py). Each writes its keys into a copy of the bench file
or, with `--write`, into the file itself, comments kept (bench_file.py).

Rehearsal on the twin: `--twin TRUTH.toml` on an emulated bench builds the world from another bench file
(its arm, its cameras' intrinsics and distortion, its mount, even a tilt: `emulated_tilt_deg`), so the
result can be compared with the truth; `hil run --bench BENCH.calibrated.toml --twin TRUTH.toml` then
runs the job against that truth. Through real transports: `hil emulate bench --bench TRUTH.toml` and the
physical bench file of BENCH pointing at it.
"""
