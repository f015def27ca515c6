"""Benchmark: accuracy of the cube angle in the gripper camera near the square pose.

The wrist servos the cube's image angle to 0, so what matters is the error within a few degrees
of square. Seeded views of the default work cell's cubes from the gripper camera at Z_move,
the tool turned -3..3 deg off each cube and 3 mm off centre; the error against the rendered
truth (`image_angle_of_square`) of Tsai's projection method on the detector's thresholded top
face and on its soft mask (`soft_region`, what the bench uses). Reports |error| median, p95 and
max in degrees (an accuracy figure, not a timing one).
"""

from __future__ import annotations

import math

import numpy as np

from control.task import PickPlaceConfig
from control.vision.contours import soft_region
from control.vision.orientation import estimate_orientation_projection
from control.vision.pipeline import candidate_blobs, top_face
from hil.run.cameras import gripper_mount, pinhole_model
from hil.run.config import load_bench
from sim_backends.pinhole import image_angle_of_square
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import render


def angle_errors(views_per_cube: int = 12, seed: int = 0) -> dict[str, np.ndarray]:
    """|error| [deg] per view, for the thresholded region ("region") and the soft mask ("soft")."""
    bench, cfg, cell = load_bench(), PickPlaceConfig(), default_workcell()
    camera = pinhole_model(bench.gripper)
    rng = np.random.default_rng(seed)
    errors: dict[str, list[float]] = {"region": [], "soft": []}
    for obj in [o for o in cell.objects if o.kind == "cube"]:
        mount = gripper_mount(bench, cfg.z_move, obj.visible_height)
        for _ in range(views_per_cube):
            yaw = obj.yaw + math.radians(rng.uniform(-3.0, 3.0))
            tool = np.eye(4)
            c, s = math.cos(yaw), math.sin(yaw)
            tool[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])  # z down, x along yaw
            tool[:3, 3] = [obj.position[0] + rng.uniform(-0.003, 0.003), obj.position[1] + rng.uniform(-0.003, 0.003),
                           cfg.z_move]
            pose = mount.camera_pose(tool)
            image = render(cell, pose, camera, rng=np.random.default_rng(int(rng.integers(1 << 31))))
            blobs, hsv = candidate_blobs(image)
            near = [b for b in blobs if b.colour == obj.colour and not b.hole]
            blob = min(near, key=lambda b: math.hypot(b.centroid[0] - cfg.x_ref[0], b.centroid[1] - cfg.x_ref[1]))
            face = top_face(blob, hsv) or blob
            truth = image_angle_of_square(obj.yaw, pose)
            for name, source in (("region", face.region), ("soft", soft_region(image, face)[0])):
                error = estimate_orientation_projection(source, "square").angle_rad - truth
                errors[name].append(abs(math.degrees((error + math.pi / 4) % (math.pi / 2) - math.pi / 4)))
    return {k: np.array(v) for k, v in errors.items()}


def run(views_per_cube: int = 12) -> dict[str, float]:
    """Median, p95 and max |error| [deg] of both sources."""
    out: dict[str, float] = {}
    for name, e in angle_errors(views_per_cube).items():
        out[f"{name}_median_deg"] = float(np.median(e))
        out[f"{name}_p95_deg"] = float(np.percentile(e, 95))
        out[f"{name}_max_deg"] = float(e.max())
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:20s} {value:9.3f}")
