"""Write the small vendor-style STEP parts (and one STL) under assets/parts/ with OpenCASCADE (``pip install cadquery-ocp``).

    python tools/make_step_parts.py

Each part is a solid of lab hardware at most 100 mm across, in millimetres, its origin at the centre of its base
(the face it stands on), z up: what a vendor's STEP download looks like. The tests and the scene-file tutorial
(docs/scene_files.md) build scenes from them; nothing at run time needs OpenCASCADE's writer (reading goes
through cascadio, a dependency).
"""
from __future__ import annotations

import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "assets" / "parts"


def _solids():
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut, BRepAlgoAPI_Fuse
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2, gp_Dir, gp_Pnt

    def cylinder(r, z0, h, x=0.0, y=0.0):
        return BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(x, y, z0), gp_Dir(0, 0, 1)), r, h).Shape()

    def box(x0, y0, z0, dx, dy, dz):
        return BRepPrimAPI_MakeBox(gp_Pnt(x0, y0, z0), dx, dy, dz).Shape()

    # 1/2" post, 75 mm tall (Thorlabs TR75-class): a plain cylinder.
    post = cylinder(6.35, 0.0, 75.0)
    # Post holder, 50 mm: a 25 mm barrel with a 13 mm bore 40 mm deep, on a 40 x 40 x 6 mm foot.
    holder = BRepAlgoAPI_Cut(BRepAlgoAPI_Fuse(cylinder(12.5, 0.0, 50.0), box(-20, -20, 0, 40, 40, 6)).Shape(),
                             cylinder(6.5, 10.0, 45.0)).Shape()
    # Kinematic-mount style plate: 60 x 60 x 12 mm with a 25 mm clear aperture through it.
    plate = BRepAlgoAPI_Cut(box(-30, -30, 0, 60, 60, 12), cylinder(12.5, -1.0, 14.0)).Shape()
    return {"post_12mm_75.step": ("1/2 inch post 75 mm", post),
            "post_holder_50.step": ("post holder 50 mm", holder),
            "aperture_plate_60.step": ("aperture plate 60 mm", plate)}


def write_step(path: Path, product: str, shape) -> None:
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    writer = STEPControl_Writer()
    Interface_Static.SetCVal_s("write.step.unit", "MM")
    Interface_Static.SetCVal_s("write.step.product.name", product)
    writer.Transfer(shape, STEPControl_AsIs)
    if writer.Write(str(path)) != IFSelect_RetDone:
        raise SystemExit(f"OpenCASCADE could not write {path}")


def main() -> None:
    try:
        solids = _solids()
    except ImportError:
        raise SystemExit("this script needs OpenCASCADE's Python binding: pip install cadquery-ocp") from None
    OUT.mkdir(parents=True, exist_ok=True)
    for name, (product, shape) in solids.items():
        write_step(OUT / name, product, shape)
        text = (OUT / name).read_text()
        # The writer stamps the time of writing; a fixed stamp keeps the file (and its cache key) reproducible.
        start = text.index("FILE_NAME(")
        stamp = text.index("'", text.index("'", start) + 1) + 1
        stamp = text.index("'", stamp) + 1, text.index("'", text.index("'", stamp) + 1)
        (OUT / name).write_text(text[:stamp[0]] + "2026-01-01T00:00:00" + text[stamp[1]:])
        print(f"wrote {OUT / name}")
    write_stage_mesh(OUT / "xy_stage_70.stl")
    print(f"wrote {OUT / 'xy_stage_70.stl'}")


def write_stage_mesh(path: Path) -> None:
    """A mesh part (STL, mm): a 70 x 70 mm XY stage, 30 mm tall, with a 40 x 40 x 8 mm top carriage."""
    import trimesh

    base = trimesh.creation.box(extents=[70, 70, 30], transform=trimesh.transformations.translation_matrix([0, 0, 15]))
    top = trimesh.creation.box(extents=[40, 40, 8], transform=trimesh.transformations.translation_matrix([0, 0, 34]))
    trimesh.boolean.union([base, top]).export(path)


if __name__ == "__main__":
    sys.exit(main())
