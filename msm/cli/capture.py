"""``msm capture``: camera frames or a video to a solid mesh file."""
from __future__ import annotations

from pathlib import Path

VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm", ".wmv")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "capture", help="frames or a video of a fruit -> solid mesh (PLY/STL/OBJ)",
        description="Segment the fruit in each frame and build its solid: one view -> solid of "
                    "revolution, 2-3 orthogonal views (front, side, top) -> visual hull with "
                    "elliptic sections, a turntable sequence -> visual hull. Orthographic camera. "
                    "Without a scale reference the shape is unit-less.")
    p.add_argument("inputs", nargs="+", metavar="FRAMES_OR_VIDEO",
                   help="image files, folders of frames (natural sort) or a video")
    p.add_argument("-o", "--output", required=True, help="mesh file to write (.ply, .stl, .obj, .glb)")
    p.add_argument("--views", choices=["auto", "single", "orthogonal", "turntable"], default="auto")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--marker-mm", type=float, help="side of the ArUco marker's black square in view, mm")
    g.add_argument("--px-mm", type=float, help="pixel size, mm per pixel")
    g.add_argument("--disc-mm", type=float, help="diameter of a disc/coin in view, mm")
    g.add_argument("--diameter-mm", type=float,
                   help="the fruit's measured diameter (largest width across its axis), mm")
    p.add_argument("--marker-dict", default="DICT_4X4_50", help="ArUco dictionary (default DICT_4X4_50)")
    p.add_argument("--angles-deg", type=str, default=None,
                   help="turntable angles per frame, comma-separated degrees (default: equal steps over one turn)")
    p.add_argument("--step-deg", type=float, default=None, help="turntable angle step per frame, degrees")
    p.add_argument("--axis", choices=["vertical", "horizontal"], default="vertical",
                   help="turntable axis direction in the image")
    p.add_argument("--resolution", type=int, default=128, help="voxels along the longest extent")
    p.add_argument("--open-px", default="auto", help="opening diameter (px) that removes stalks; 'auto'")
    p.add_argument("--every", type=int, default=1, help="video: keep every k-th frame")
    p.add_argument("--start-s", type=float, default=None, help="video: first time, s")
    p.add_argument("--end-s", type=float, default=None, help="video: last time, s")
    return p


def run(args) -> int:
    import warnings

    import numpy as np

    from msm.cli import UserError
    from shape_capture.capture import from_images, from_video
    from shape_capture.scale import Scale

    mm = 1e-3
    if args.marker_mm is not None:
        scale = Scale(marker_side=args.marker_mm * mm, dictionary=args.marker_dict)
    elif args.px_mm is not None:
        scale = Scale(pixel_size=args.px_mm * mm)
    elif args.disc_mm is not None:
        scale = Scale(disc_diameter=args.disc_mm * mm)
    elif args.diameter_mm is not None:
        scale = Scale(known_diameter=args.diameter_mm * mm)
    else:
        scale = None
    angles = None
    if args.angles_deg:
        try:
            angles = [float(a) for a in args.angles_deg.split(",")]
        except ValueError:
            raise UserError(f"--angles-deg must be comma-separated numbers, got {args.angles_deg!r}")
    open_px = args.open_px if args.open_px == "auto" else int(args.open_px)
    out = Path(args.output)
    if out.suffix.lower() not in (".ply", ".stl", ".obj", ".glb", ".off"):
        raise UserError(f"{out}: output must be a .ply, .stl, .obj, .off or .glb mesh file")
    kw = dict(views=args.views, scale=scale, angles=angles, step_deg=args.step_deg, axis=args.axis,
              resolution=args.resolution, open_px=open_px, warn=False)
    videos = [p for p in args.inputs if Path(p).suffix.lower() in VIDEO_SUFFIXES]
    if videos:
        if len(args.inputs) != 1:
            raise UserError("give one video, or image files/folders, not both")
        if args.views == "auto":
            kw["views"] = "turntable"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            shape = from_video(videos[0], step=args.every, start_s=args.start_s, end_s=args.end_s, **kw)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            shape = from_images(args.inputs, **kw)
    shape.save_mesh(out)
    md = shape.metadata
    u = shape.units
    ext = np.diff(shape.bounds, axis=0).ravel()
    if u == "m":
        print(f"volume   {shape.volume * 1e6:.2f} cm^3")
        print(f"extents  {ext[0] * 1e3:.1f} x {ext[1] * 1e3:.1f} x {ext[2] * 1e3:.1f} mm")
    else:
        print(f"volume   {shape.volume:.4g} px^3 (UNIT-LESS: no scale reference)")
        print(f"extents  {ext[0]:.1f} x {ext[1]:.1f} x {ext[2]:.1f} px (unit-less)")
    print(f"units    {u}   scale: {md.get('scale_method')}"
          + (f" ({md['pixel_size_m'] * 1e3:.4g} mm/px)" if md.get("pixel_size_m") else ""))
    print(f"solid    {md.get('solid')} from {md.get('n_frames')} frame(s), {md.get('views')} views, "
          f"orthographic camera, grid {'x'.join(map(str, shape.grid.shape))}")
    for w in md.get("warnings", []):
        print(f"warning: {w}")
    print(f"wrote    {out}")
    return 0
