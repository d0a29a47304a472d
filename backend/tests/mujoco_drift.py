"""Loads a ZeroScene MJCF export in MuJoCo, simulates it and prints each free body's drift.

Usage: python mujoco_drift.py DIR/scene.xml [SECONDS] [--urdf DIR/scene.urdf]
Prints one JSON object: {"mujoco", "timestep", "steps", "bodies": [{"name", "mass",
"translation_m", "rotation_deg", "finite"}], "urdf": {...} when asked}.
"""

import json
import math
import sys

import mujoco


def quat_angle_deg(a, b):
    # Angle of the rotation between unit quaternions a and b (w, x, y, z).
    dot = abs(sum(x * y for x, y in zip(a, b)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def drift(model_path, seconds):
    model = mujoco.MjModel.from_xml_path(model_path)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    free = []
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            adr = model.jnt_qposadr[j]
            body = model.jnt_bodyid[j]
            free.append((mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body), adr, body))
    start = {name: data.qpos[adr:adr + 7].copy() for name, adr, _ in free}
    steps = int(round(seconds / model.opt.timestep))
    for _ in range(steps):
        mujoco.mj_step(model, data)
    bodies = []
    for name, adr, body in free:
        q0, q1 = start[name], data.qpos[adr:adr + 7]
        finite = all(math.isfinite(x) for x in q1)
        bodies.append({
            "name": name,
            "mass": float(model.body_mass[body]),
            "translation_m": float(math.dist(q0[:3], q1[:3])) if finite else None,
            "rotation_deg": quat_angle_deg(q0[3:], q1[3:]) if finite else None,
            "finite": finite,
        })
    return model, {
        "timestep": model.opt.timestep,
        "steps": steps,
        "gravity": [float(g) for g in model.opt.gravity],
        "nbody": model.nbody,
        "ngeom": model.ngeom,
        "bodies": bodies,
    }


def main():
    args = sys.argv[1:]
    urdf = None
    if "--urdf" in args:
        i = args.index("--urdf")
        urdf = args[i + 1]
        del args[i:i + 2]
    seconds = float(args[1]) if len(args) > 1 else 2.0
    _, out = drift(args[0], seconds)
    out["mujoco"] = mujoco.__version__
    if urdf:
        try:
            model = mujoco.MjModel.from_xml_path(urdf)
            out["urdf"] = {"loaded": True, "nbody": model.nbody, "njnt": model.njnt, "ngeom": model.ngeom}
        except Exception as e:  # report, the Rust test decides
            out["urdf"] = {"loaded": False, "error": str(e)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
