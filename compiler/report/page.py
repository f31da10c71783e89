"""The design report: ``report.html`` from templates/report.html.tmpl.

The page is self-contained: every image is a file beside it in ``renders/`` (relative
links; no network), the plots are inline SVG.  The template receives numbers, lists and
validated names only (autoescaped anyway); every layout decision is made here.
"""

from __future__ import annotations

import math
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np

from ..fdm.bands import BandRules
from ..fdm.printing import filament_names, layer_runs, layer_tools, summary
from ..model.design import Design
from ..model.names import HEX_RE
from ..model.outputs import (
    COLORMAP_PNG,
    HEIGHTMAP_PNG,
    PRINT_MD,
    RENDERS,
    REPORT_HTML,
    SWEEP_GIF,
    family_files,
    filament_stl,
    view_render,
)
from ..model.pngio import save_png, save_rgba_png
from .viewer import write_viewer

_TEMPLATE = Path(__file__).resolve().parents[2] / "templates" / "report.html.tmpl"

#: viridis-like ramp for the height map (sRGB anchors, low to high)
_RAMP = np.array([
    [0.267, 0.005, 0.329], [0.231, 0.322, 0.545], [0.129, 0.569, 0.549],
    [0.369, 0.788, 0.384], [0.993, 0.906, 0.144],
])


def height_image(heights: np.ndarray) -> np.ndarray:
    """Height map as sRGB, shape (ny, nx, 3): viridis-like ramp from min to max height."""
    h = np.asarray(heights, np.float64)
    lo, hi = float(h.min()), float(h.max())
    t = np.zeros_like(h) if hi <= lo else (h - lo) / (hi - lo)
    x = t * (len(_RAMP) - 1)
    k = np.clip(np.floor(x).astype(int), 0, len(_RAMP) - 2)
    u = (x - k)[..., None]
    return _RAMP[k] * (1 - u) + _RAMP[k + 1] * u


def curve_plot(history: list[dict], width: int = 640, height: int = 240) -> dict[str, Any]:
    """SVG geometry of the loss and exact-MSE curves (log10 y when all values are > 0).

    Returns
    -------
    dict with ``width``, ``height``, ``series`` (list of {name, color, points "x,y ..."}),
    ``yticks`` / ``xticks`` (lists of {pos, label}) and ``log`` (bool); empty series when
    the history has no numbers.
    """
    pad_l, pad_r, pad_t, pad_b = 64, 12, 12, 28
    names = (("loss", "#1f77b4"), ("exact_mse", "#d62728"))
    words = {"loss": "smoothed objective (what the optimiser minimises)",
             "exact_mse": "exact MSE (hard-visibility render)"}
    pts: dict[str, list[tuple[float, float]]] = {n: [] for n, _ in names}
    for i, rec in enumerate(history or []):
        x = float(i)
        for n, _ in names:
            v = rec.get(n)
            if isinstance(v, (int, float)) and math.isfinite(v):
                pts[n].append((x, float(v)))
    vals = [v for n in pts for _, v in pts[n]]
    out: dict[str, Any] = {"width": width, "height": height, "series": [], "yticks": [],
                           "xticks": [], "log": False, "pad_l": pad_l, "pad_t": pad_t,
                           "inner_w": width - pad_l - pad_r, "inner_h": height - pad_t - pad_b}
    if not vals:
        return out
    log = min(vals) > 0
    f = (lambda v: math.log10(v)) if log else (lambda v: v)
    ys = [f(v) for v in vals]
    y0, y1 = min(ys), max(ys)
    if y1 - y0 < 1e-12:
        y0, y1 = y0 - 0.5, y1 + 0.5
    n_x = max(len(history) - 1, 1)
    iw, ih = out["inner_w"], out["inner_h"]

    def sx(x: float) -> float:
        return pad_l + iw * x / n_x

    def sy(v: float) -> float:
        return pad_t + ih * (1.0 - (f(v) - y0) / (y1 - y0))

    for n, color in names:
        if pts[n]:
            text = " ".join(f"{sx(x):.2f},{sy(v):.2f}" for x, v in pts[n])
            out["series"].append({"name": words[n], "color": color, "points": text})
    for k in range(5):
        yv = y0 + (y1 - y0) * k / 4
        label = f"{10 ** yv:.3g}" if log else f"{yv:.3g}"
        out["yticks"].append({"pos": f"{pad_t + ih * (1 - k / 4):.2f}", "label": label})
    for xv in sorted({round(n_x * k / 4) for k in range(5)}):
        out["xticks"].append({"pos": f"{sx(xv):.2f}", "label": str(xv)})
    out["log"] = log
    return out


def _triangles(metrics: dict) -> dict[str, Any]:
    """Triangle counts as the mesh stage or the streamed writers recorded them (None when no
    mesh output was written)."""
    mesh_info = metrics.get("mesh") if isinstance(metrics, dict) else None
    if isinstance(mesh_info, dict) and "triangles" in mesh_info:
        return {"total": mesh_info["triangles"], "per_part": mesh_info.get("per_part", [])}
    return {"total": None, "per_part": []}


def _files(out_dir: Path) -> list[dict[str, Any]]:
    rows = []
    for p in sorted(out_dir.rglob("*")):
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(out_dir).parts):
            rel = p.relative_to(out_dir).as_posix()
            rows.append({"name": rel, "href": urllib.parse.quote(rel), "bytes": p.stat().st_size,
                         "size": _human(p.stat().st_size)})
    return rows


def _human(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return f"{n} B"


def _view_metrics(metrics: dict) -> dict[str, dict]:
    """Per-view metrics from validate()'s ``{"views": {...}}`` or a flat {name: {...}}."""
    if isinstance(metrics, dict) and isinstance(metrics.get("views"), dict):
        return metrics["views"]
    return {k: v for k, v in (metrics or {}).items() if isinstance(v, dict)}


#: the report's images of a view: (caption, render kind (outputs.VIEW_RENDERS), metrics key of
#: its PSNR or None)
_CELLS = (("target", "target", None), ("ideal", "ideal", "ideal"), ("persp", "persp", "persp"),
          ("lit", "lit", "lit"), ("cone, worst of 4", "cone", "cone_worst"),
          ("POV-Ray ideal", "pov", "pov"), ("POV-Ray lit", "pov-lit", "pov_lit"), ("photo", "photo", None))


def _view_row(t: Any, m: dict, renders: Path) -> dict[str, Any]:
    """One view's row of the report: target, the four figures of viewing.md (ideal, persp,
    lit, the cone's worst direction), POV-Ray's ideal and lit renders, the photo; the floor."""
    hgt, wid = t.rgb.shape[:2]
    cells = []
    for label, kind, key in _CELLS:
        fname = view_render(t.name, kind)
        if not (renders.parent / fname).exists():
            cells.append({"label": label, "src": None, "pixelated": False, "mse": None, "psnr": None})
            continue
        cell: dict[str, Any] = {"label": label, "src": urllib.parse.quote(fname),
                                "pixelated": label != "photo", "mse": None, "psnr": None}
        if key and f"mse_{key}" in m:
            cell["mse"] = f"{m[f'mse_{key}']:.5f}"
            cell["psnr"] = f"{m[f'psnr_{key}']:.2f}"
        cells.append(cell)
    floor = ", ".join(f"{f} {m[f'psnr_floor_{f}']:.2f}" for f in ("ideal", "cone", "persp", "lit")
                      if f"psnr_floor_{f}" in m)
    return {
        "name": t.name, "azimuth": f"{t.azimuth:g}", "elevation": f"{t.elevation:g}",
        "size": f"{wid} x {hgt}", "cells": cells,
        "cone": (f"cone mean {m['psnr_cone']:.2f} dB, worst {m['psnr_cone_worst']:.2f} dB"
                 if "psnr_cone" in m else None),
        "floor": f"floor (best flat plate): {floor} dB" if floor else None,
        "agree": (f"POV-Ray vs exact: ideal {m['agree_db']:.1f} dB, lit {m['agree_db_lit']:.1f} dB "
                  f"apart ({100 * m['agree_frac_4_255']:.1f}% / {100 * m['agree_frac_4_255_lit']:.1f}% of "
                  f"pixels within 4/255: POV-Ray samples each pixel's area on its own, so "
                  f"pixels across bar edges differ while flat faces agree)"
                  if "agree_db_lit" in m else None),
        "img_w": int(wid * max(1, round(256 / max(wid, hgt)))),
        "looks_like": _looks_like(t.name, m.get("distinct") or {}),
    }


def _looks_like(name: str, distinct: dict) -> list[dict[str, Any]]:
    """viewing.md section 5 for one view: per figure (ideal, lit) the view its render looks most
    like, whether that is its own, and the winning score (correlation, or MSE)."""
    out = []
    for fig in ("ideal", "lit"):
        d = distinct.get(fig)
        if not d:
            continue
        own = d["scores"].get(name)
        score = f"{d['by']} {own:.3f}" if own is not None else d["by"]
        best = d["scores"].get(d["looks_like"])
        if not d["distinct"] and best is not None:
            score += f", {d['looks_like']} {best:.3f}"
        out.append({"figure": fig, "view": d["looks_like"], "own": bool(d["distinct"]), "score": score})
    return out


def _distinct_text(entries: list) -> str:
    """The renders that look more like another view's target than their own."""
    return "; ".join(f"{v} {f} looks like {o}" for v, f, o in entries)


def _floor_text(entries: list) -> str:
    """The views that do not beat their floor by 1 dB, each said as what happened."""
    out = []
    for b in entries:
        where = "within 1 dB of its floor" if b["psnr"] >= b["floor"] else "below its floor"
        out.append(f"{b['view']} {b['figure']} {b['psnr']:.2f} dB, {where} {b['floor']:.2f} dB")
    return "; ".join(out)


def _viewing_text(metrics: dict) -> str:
    """The viewing model the figures use (the project's viewing.md), one sentence."""
    v = metrics.get("viewing") if isinstance(metrics, dict) else None
    if not isinstance(v, dict):
        return "Figures of the ideal viewer."
    smp = v.get("samples", {})
    return (f"Figures of the viewing model (the compiler's viewing.md, not in this folder): "
            f"ideal (orthographic, unlit), cone (+-{v.get('cone_deg')} deg), "
            f"persp (eye at {v.get('distance_mm')} mm), lit (persp under the {v.get('light')} sky); "
            f"each an exact render, {', '.join(f'{k} {n} x {n}' for k, n in smp.items())} "
            f"jittered rays per pixel ({v.get('sampling', '')}).")


def _info(design: Design, metrics: dict) -> list[tuple[str, str]]:
    """The design's summary table: grid, plate, heights, colours, triangles, validation."""
    g, h = design.grid, design.heights
    info = [
        ("grid", f"{g.nx} x {g.ny} bars"),
        ("plate", f"{g.size_x:g} x {g.size_y:g} mm, base {g.base:g} mm"),
        ("bar width", f"{g.w:.4g} mm"),
        ("height range", f"{h.min():.3f} .. {h.max():.3f} mm above the base"),
        ("side segments", str(len(design.segments))),
        ("colours", f"palette of {len(design.palette)}" if design.palette else "full colour"),
        ("seed", str(design.seed)),
    ]
    shape = metrics.get("shape") if isinstance(metrics, dict) else None
    if isinstance(shape, dict) and "why" in shape:  # surface.shape auto: which was kept and why
        info.append(("shape", f"{shape['kept']} kept: {shape['why']}"))
    tri = _triangles(metrics)
    info.append(("triangles", f"{tri['total']:,}" if tri["total"] is not None else "n/a"))
    for part in tri["per_part"]:
        info.append((f"triangles, palette {part['index']}", f"{part['triangles']:,}"))
    pov = metrics.get("povray", {}) if isinstance(metrics, dict) else {}
    if "supersample" in pov:
        text = f"POV-Ray {pov.get('version', '')}, {pov['supersample']}x{pov['supersample']} "
        text += "samples per pixel"
        if "seconds" in pov:
            text += f", {pov['seconds']:.1f} s"
        info.append(("validation", text.replace("POV-Ray ,", "POV-Ray,")))
    return info


def _print_section(design: Design, out_dir: Path) -> dict[str, Any] | None:
    """The report's Print section of a banded design (printing.summary: slots, layers,
    colour changes, purge; links to print.md, the slicer projects and the slot STLs that were
    written), or None for a full-colour or PolyJet design.  Filament names are the user's
    text: the template escapes them."""
    rules = BandRules.of_spec(design.spec)
    if design.bands is None or not design.palette or rules is None:
        return None
    s = summary(design, rules)
    names = filament_names(design)

    def link(rel: str) -> str | None:
        return urllib.parse.quote(rel) if (out_dir / rel).is_file() else None

    slots = []
    for row in s["slots"]:
        stl = filament_stl(design.name, row["slot"] - 1, row["color"])
        slots.append({**row, "swatch": row["color"] if HEX_RE.fullmatch(row["color"]) else None,
                      "name": names.get(row["color"]) or row["color"], "stl": stl,
                      "stl_href": link(stl)})
    projects = [{"family": fam, "file": f, "href": link(f)} for fam, f in family_files(design.name).items()]
    printer = (design.spec or {}).get("printer") or {}
    return {
        **s, "slots": slots, "runs": layer_runs(layer_tools(design, rules)),
        "nozzle_mm": f"{rules.nozzle_mm:g}", "layer": f"{rules.layer_mm:g}",
        "first_layer": f"{rules.first_layer_mm:g}", "min_band_mm": f"{rules.min_band_mm:g}",
        "per_change_mm3": f"{s['purge_per_change_mm3']:g}", "purge": f"{s['purge_mm3']:g}",
        "purge_g": f"{s['purge_g']:g}", "palette_from": printer.get("palette_from"),
        "print_md": link(PRINT_MD), "projects": [p for p in projects if p["href"]],
    }


def write_report(design: Design, targets: tuple, metrics: dict, history: list[dict],
                 out_dir: Path, mesh: Any = None) -> Path:
    """Write ``out_dir/report.html`` (and its images in ``out_dir/renders/``).

    Parameters
    ----------
    design : Design.
    targets : tuple of compiler.model.problem.ViewTarget.
    metrics : dict, metrics.json's content (``{"views": {name: {...}}, ...}``) or a flat
        per-view dict; ``metrics["mesh"]["triangles"]`` is used when present.
    history : list of dict with ``step``, ``loss`` and optionally ``exact_mse``.
    out_dir : Path of the build folder.
    mesh : a capped design's mesh (mesh.shaped.design_mesh) for the 3D viewer, or None.

    Returns
    -------
    Path of report.html.
    """
    import jinja2

    out_dir = Path(out_dir)
    renders = out_dir / RENDERS
    renders.mkdir(parents=True, exist_ok=True)
    save_png(out_dir / HEIGHTMAP_PNG, height_image(design.heights))
    save_png(out_dir / COLORMAP_PNG, design.colors)
    per_view = _view_metrics(metrics)
    rows = []
    for t in targets:
        save_rgba_png(out_dir / view_render(t.name, "target"), t.rgb, t.alpha)
        rows.append(_view_row(t, per_view.get(t.name, {}), renders))
    g, h = design.grid, design.heights
    scale = max(1, round(256 / max(g.nx, g.ny)))
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATE.parent)), autoescape=True,
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
    )
    path = out_dir / REPORT_HTML
    viewer = write_viewer(design, targets, out_dir, mesh)  # mesh: a capped design's (issue 22)
    # list files before writing the page, then add the page itself
    files = _files(out_dir)
    html = env.get_template(_TEMPLATE.name).render(
        name=design.name, info=_info(design, metrics), views=rows, plot=curve_plot(history),
        viewing=_viewing_text(metrics),
        below_floor=_floor_text(metrics.get("below_floor") or []),
        not_distinct=_distinct_text(metrics.get("not_distinct") or []),
        maps={"w": g.nx * scale, "h": g.ny * scale, "h_min": f"{h.min():.2f}",
              "h_max": f"{h.max():.2f}"},
        sweep=(out_dir / SWEEP_GIF).exists(), files=files, viewer=viewer,
        printing=_print_section(design, out_dir),
    )
    path.write_text(html, encoding="utf-8", newline="\n")
    return path
