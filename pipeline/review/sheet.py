"""Review sheets: every model of a category seen from the front, the side and the top.

:func:`write_review_sheets` writes, per category, a PNG sheet (one row per model, least
confident first: :func:`pipeline.review.filters.review_confidence`) of the canonical
model's three views with the canonical axes drawn (red +x forward, green +y up, blue +z),
and the record's id, confidence, where its frame comes from and its symmetry label beside
them; plus ``index.html`` listing every sheet with a table of the same figures, for a
browser. No Blender: the views are Embree ray casts (:class:`pipeline.geometry.raycast.RaycastScene`)
shaded by their normals, drawn with PIL.

Views (:data:`VIEWS`, OpenCV cameras on a canonical axis, looking at the origin from
:data:`CAMERA_DISTANCE` bounding radii): ``front`` from +x (the object faces the viewer,
+y up the image, +z to the left), ``side`` from +z (+x forward to the right), ``top``
from +y (+x forward up the image, +z to the right). An axis pointing at the viewer is
drawn as a dot in a circle, one pointing away as a cross in a circle.

:func:`render_views` and :func:`write_view_pngs` are the same views without the sheet,
for ``--orient-cmd`` proposers (:mod:`pipeline.assets.orient_cmd`).
"""
from __future__ import annotations

import html
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import trimesh

from ..assets.catalog import Catalog, CatalogRecord
from ..core.errors import InputError, PoseforgeError
from ..geometry.model_views import BACKGROUND, VIEWS, label_font, render_views
from .filters import review_confidence

#: Label colour, rows (models) per sheet page, the width of a row's text panel and the
#: header's height (px).
TEXT_RGB = (235, 235, 235)
ROWS_PER_PAGE = 20
TEXT_WIDTH = 400
HEADER_HEIGHT = 44


# --- sheets ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SheetRow:
    """One model's row on a sheet: ``record_id``, its ``confidence``, the figures shown
    (``lines``), and where the row's tiles are in the page PNG: ``page`` (file name),
    ``top`` (px) and ``tiles`` (view name → ``(x0, y0)`` of the ``size`` x ``size`` tile)."""

    record_id: str
    confidence: float
    lines: list[str]
    page: str
    top: int
    tiles: dict[str, tuple[int, int]]
    error: str | None = None


@dataclass
class SheetReport:
    """What :func:`write_review_sheets` wrote: category → its rows (all pages), the
    ``pages`` (file names, per category) and the ``index`` (``index.html``)."""

    rows: dict[str, list[SheetRow]] = field(default_factory=dict)
    pages: dict[str, list[str]] = field(default_factory=dict)
    index: Path | None = None
    size: int = 160

    def summary(self) -> str:
        n = sum(len(r) for r in self.rows.values())
        failed = sum(r.error is not None for rows in self.rows.values() for r in rows)
        return (f"{n} models in {len(self.rows)} categories on {sum(len(p) for p in self.pages.values())} sheets"
                + (f" ({failed} could not be drawn)" if failed else ""))


def record_lines(record: CatalogRecord) -> list[str]:
    """The figures a sheet prints beside a model."""
    o = record.orientation or {}
    prov = record.provenance or {}
    source = o.get("up_source", "?")
    lines = [record.id, f"confidence {review_confidence(record):.2f}", f"frame: {source} (pose {prov.get('pose', '?')})"]
    if o.get("exemplar"):
        lines.append(f"exemplar {o['exemplar']}")
        if isinstance(o.get("residual"), (int, float)):
            lines.append(f"residual {o['residual']:.3f}")
    lines.append(f"symmetry {record.symmetry}")
    lines.append("size " + " x ".join(f"{v:.3g}" for v in record.size) + " m")
    lines += [str(w)[:64] for w in (record.warnings or [])[:3]]
    return lines


def slug(text: str) -> str:
    """A file-name-safe form of a category name."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text).strip("_") or "category"


def _load_canonical(catalog: Catalog, record: CatalogRecord) -> trimesh.Trimesh:
    from ..assets.align import canonical_mesh

    return canonical_mesh(catalog, record)


def write_review_sheets(catalog_root: str | os.PathLike, out_dir: str | os.PathLike, category: str | None = None,
                        size: int = 160, progress: Callable[[str], None] | None = None) -> SheetReport:
    """Write the review sheets of the catalog at ``catalog_root`` (or of one ``category``)
    into ``out_dir``: ``<category>.png`` (``-2.png`` ... past :data:`ROWS_PER_PAGE` models)
    and ``index.html``. A model that cannot be drawn (a missing model file) gets a row
    saying why; the rest go on. Returns a :class:`SheetReport`."""
    from PIL import Image, ImageDraw

    from ..core.io_utils import atomic_path

    say = progress or (lambda line: None)
    catalog = Catalog.load(Path(catalog_root))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    groups: dict[str, list[CatalogRecord]] = {}
    for rec in catalog:
        name = rec.category or "uncategorized"
        if category is None or name.lower() == category.lower():
            groups.setdefault(name, []).append(rec)
    if category is not None and not groups:
        raise InputError(f"no record of category {category!r}", catalog.root / "catalog.json")
    report = SheetReport(size=size)
    font, title_font = label_font(12), label_font(15)
    used_slugs: set[str] = set()
    for name in sorted(groups):
        records = sorted(groups[name], key=review_confidence)  # stable: ties in catalog order
        base = slug(name)
        while base in used_slugs:
            base += "_"
        used_slugs.add(base)
        rows: list[SheetRow] = []
        pages: list[str] = []
        for p0 in range(0, len(records), ROWS_PER_PAGE):
            chunk = records[p0:p0 + ROWS_PER_PAGE]
            page = f"{base}.png" if p0 == 0 else f"{base}-{p0 // ROWS_PER_PAGE + 1}.png"
            width = len(VIEWS) * size + TEXT_WIDTH
            sheet = Image.new("RGB", (width, HEADER_HEIGHT + len(chunk) * size), BACKGROUND)
            draw = ImageDraw.Draw(sheet)
            draw.text((6, 6), f"{name}: {len(records)} models, least confident first", fill=TEXT_RGB, font=title_font)
            for k, view in enumerate(VIEWS):
                draw.text((k * size + 4, HEADER_HEIGHT - 16), view.name, fill=TEXT_RGB, font=font)
            for r, rec in enumerate(chunk):
                top = HEADER_HEIGHT + r * size
                tiles = {view.name: (k * size, top) for k, view in enumerate(VIEWS)}
                lines = record_lines(rec)
                error = None
                try:
                    for rv in render_views(_load_canonical(catalog, rec), size):
                        sheet.paste(Image.fromarray(rv.image), tiles[rv.view.name])
                except PoseforgeError as e:
                    error = str(e)
                    lines = lines[:1] + [f"cannot draw: {error}"[:64]] + lines[1:]
                draw.line([(0, top), (width, top)], fill=(70, 70, 76))
                for i, line in enumerate(lines):
                    draw.text((len(VIEWS) * size + 6, top + 4 + 15 * i), line, fill=TEXT_RGB, font=font)
                rows.append(SheetRow(rec.id, review_confidence(rec), lines, page, top, tiles, error))
            with atomic_path(out / page) as tmp:
                sheet.save(tmp, format="PNG")
            pages.append(page)
            say(f"sheet   {out / page} ({len(chunk)} models)")
        report.rows[name], report.pages[name] = rows, pages
    report.index = out / "index.html"
    with atomic_path(report.index) as tmp:
        tmp.write_text(_index_html(catalog, report), encoding="utf-8")
    return report


def _index_html(catalog: Catalog, report: SheetReport) -> str:
    esc = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>poseforge review sheets</title>",
             "<style>body{font-family:sans-serif;background:#202024;color:#eee}table{border-collapse:collapse}"
             "td,th{padding:2px 8px;border-bottom:1px solid #444;text-align:left}img{max-width:100%}</style>",
             f"</head><body><h1>Review sheets: {esc(str(catalog.root))}</h1>",
             "<p>Canonical views (red +x forward, green +y up, blue +z); least confident first.</p><ul>"]
    parts += [f"<li><a href='#{esc(slug(n))}'>{esc(n)}</a> ({len(report.rows[n])})</li>" for n in report.rows]
    parts.append("</ul>")
    for name, rows in report.rows.items():
        parts.append(f"<h2 id='{esc(slug(name))}'>{esc(name)}</h2>")
        parts += [f"<p><img src='{esc(page)}' alt='{esc(name)} review sheet'></p>" for page in report.pages[name]]
        parts.append("<table><tr><th>id</th><th>confidence</th><th>figures</th></tr>")
        for row in rows:
            parts.append(f"<tr><td>{esc(row.record_id)}</td><td>{row.confidence:.2f}</td>"
                         f"<td>{esc('; '.join(row.lines[2:]))}</td></tr>")
        parts.append("</table>")
    parts.append("</body></html>\n")
    return "\n".join(parts)
