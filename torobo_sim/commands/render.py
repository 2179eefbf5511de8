"""``torobo-sim render --out scene.png``: render the robot headless (MUJOCO_GL=egl unless set)."""

from __future__ import annotations

import os


def configure(p):
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--camera", default="arms", help="named camera of scene.xml (default: arms)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")


def run(args):
    os.environ.setdefault("MUJOCO_GL", "egl")
    import io

    import mujoco
    from PIL import Image

    from torobo_sim.fileio import atomic_write, check_output_path
    from torobo_sim.errors import UserError
    from torobo_sim.robot import model as rm

    if not (16 <= args.width <= 4096 and 16 <= args.height <= 4096):
        raise UserError(f"--width {args.width} --height {args.height}: each must be 16..4096")
    out = check_output_path(args.out, args.force)
    model = rm.load_model()
    if args.camera not in [model.camera(i).name for i in range(model.ncam)]:
        raise UserError(f"--camera {args.camera!r}: no such camera in the scene")
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, args.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, args.height)
    data = mujoco.MjData(model)
    data.qpos[:] = rm.hold_posture(model)
    mujoco.mj_forward(model, data)
    try:
        with mujoco.Renderer(model, height=args.height, width=args.width) as renderer:
            renderer.update_scene(data, camera=args.camera)
            pixels = renderer.render()
    except Exception as e:  # no GL available
        raise UserError(f"cannot render headless with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {e}") from None
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    with atomic_write(out) as f:
        f.write(buf.getvalue())
    print(f"wrote {out} ({args.width}x{args.height}, camera {args.camera})")
    return 0
