"""Is a polygon simple?  The one check the spec's footprint (issue 34) and the run layer's
obstacles share: shapely's validity of the polygon with these vertices (a boundary that does
not cross or touch itself, a non-zero area), reported in one line."""
from __future__ import annotations


def check_simple_polygon(vertices) -> str:
    """'' if ``vertices`` ((x, y), ...; >= 3, finite) bound a simple polygon, else what is
    wrong, e.g. 'not a simple polygon: self-intersection at (0.5, 0.5)'."""
    from shapely.geometry import MultiPoint, Polygon
    from shapely.validation import explain_validity

    poly = Polygon(vertices)
    if MultiPoint(list(vertices)).convex_hull.area == 0:
        return "not a simple polygon: its area is zero (the vertices are on one line)"
    if poly.is_valid:
        return ""
    why = explain_validity(poly)           # e.g. "Self-intersection[0.5 0.5]"
    kind, _, where = why.partition("[")
    at = ""
    if where:
        try:
            x, y = (float(t) for t in where.rstrip("]").split()[:2])
            at = f" at ({x:.6g}, {y:.6g})"
        except ValueError:
            pass
    return f"not a simple polygon: {kind.strip().lower()}{at}"
