//! Planar polygon utilities shared by the object library, the grasp computation and the metrics:
//! orientation and area, centroids, point-in-polygon, edge crossings, mitred offsetting.
//!
//! Polygons are vertex lists without a repeated closing vertex. An outer boundary runs counter-clockwise
//! and a hole clockwise, so that material is always on the left of an edge and the outward normal of
//! edge `a -> b` is the right-hand normal of `b - a`.

pub type Point = [f64; 2];

#[inline]
pub fn sub(a: Point, b: Point) -> Point {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
pub fn dot(a: Point, b: Point) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
pub fn cross(a: Point, b: Point) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
pub fn norm(a: Point) -> f64 {
    a[0].hypot(a[1])
}

/// Edges `(a, b)` of a closed polygon.
pub fn edges(poly: &[Point]) -> impl Iterator<Item = (Point, Point)> + '_ {
    (0..poly.len()).map(move |i| (poly[i], poly[(i + 1) % poly.len()]))
}

/// Signed area: positive for counter-clockwise polygons.
pub fn signed_area(poly: &[Point]) -> f64 {
    edges(poly).map(|(a, b)| cross(a, b)).sum::<f64>() / 2.0
}

/// Area-weighted centroid of a polygon with holes (holes subtract).
pub fn centroid(outer: &[Point], holes: &[Vec<Point>]) -> Point {
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for poly in std::iter::once(outer).chain(holes.iter().map(Vec::as_slice)) {
        for (p, q) in edges(poly) {
            let c = cross(p, q);
            a += c;
            cx += (p[0] + q[0]) * c;
            cy += (p[1] + q[1]) * c;
        }
    }
    [cx / (3.0 * a), cy / (3.0 * a)]
}

/// The polygon with the orientation asked for (counter-clockwise when `ccw`).
pub fn oriented(mut poly: Vec<Point>, ccw: bool) -> Vec<Point> {
    if (signed_area(&poly) > 0.0) != ccw {
        poly.reverse();
    }
    poly
}

/// Drops vertices that lie on the line through their neighbours, so that one flat face is one edge.
pub fn merge_collinear(poly: Vec<Point>) -> Vec<Point> {
    let n = poly.len();
    let keep: Vec<Point> = (0..n)
        .filter(|&i| {
            let (p, q, r) = (poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]);
            let (u, v) = (sub(q, p), sub(r, q));
            cross(u, v).abs() > 1e-12 * norm(u) * norm(v) || dot(u, v) < 0.0
        })
        .map(|i| poly[i])
        .collect();
    keep
}

/// Even-odd point-in-polygon test over a polygon with holes. Points on the boundary may go either way.
pub fn contains(outer: &[Point], holes: &[Vec<Point>], p: Point) -> bool {
    let mut inside = false;
    for poly in std::iter::once(outer).chain(holes.iter().map(Vec::as_slice)) {
        for (a, b) in edges(poly) {
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
    }
    inside
}

/// Whether the open segments `p1-p2` and `q1-q2` cross at a single interior point of both.
pub fn segments_cross(p1: Point, p2: Point, q1: Point, q2: Point) -> bool {
    let d1 = cross(sub(p2, p1), sub(q1, p1));
    let d2 = cross(sub(p2, p1), sub(q2, p1));
    let d3 = cross(sub(q2, q1), sub(p1, q1));
    let d4 = cross(sub(q2, q1), sub(p2, q1));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

/// Distance from `p` to the segment `a-b`, and the parameter of the nearest point in [0, 1].
#[inline]
pub fn point_segment_distance(p: Point, a: Point, b: Point) -> (f64, f64) {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 {
        (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
    (norm(sub(p, q)), t)
}

/// Moves every edge outward (to its right-hand side) by `d` (inward for negative `d`) and joins the
/// moved edges at their intersections (mitred corners). For a counter-clockwise outer boundary this grows
/// the shape; for a clockwise hole it shrinks the hole.
pub fn offset(poly: &[Point], d: f64) -> Vec<Point> {
    let n = poly.len();
    let lines: Vec<(Point, Point)> = edges(poly)
        .map(|(a, b)| {
            let e = sub(b, a);
            let l = norm(e);
            let normal = [e[1] / l, -e[0] / l];
            ([a[0] + d * normal[0], a[1] + d * normal[1]], e)
        })
        .collect();
    (0..n)
        .map(|i| {
            let (p, u) = lines[(i + n - 1) % n];
            let (q, v) = lines[i];
            let denom = cross(u, v);
            if denom.abs() < 1e-15 {
                q // collinear neighbours: the moved vertex is the moved edge start
            } else {
                let t = cross(sub(q, p), v) / denom;
                [p[0] + t * u[0], p[1] + t * u[1]]
            }
        })
        .collect()
}

/// A regular `n`-gon of circumradius `r` centred at the origin, counter-clockwise, first vertex on +x.
pub fn regular(n: usize, r: f64) -> Vec<Point> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            [r * a.cos(), r * a.sin()]
        })
        .collect()
}

/// Triangles of a simple counter-clockwise polygon (ear clipping; fine for the few dozen vertices of an
/// object footprint).
pub fn triangulate(poly: &[Point]) -> Vec<[Point; 3]> {
    let mut idx: Vec<usize> = (0..poly.len()).collect();
    let mut out = Vec::with_capacity(poly.len().saturating_sub(2));
    let mut guard = 0;
    while idx.len() > 3 && guard < poly.len() * poly.len() {
        guard += 1;
        let n = idx.len();
        let ear = (0..n).find(|&i| {
            let (a, b, c) = (
                poly[idx[(i + n - 1) % n]],
                poly[idx[i]],
                poly[idx[(i + 1) % n]],
            );
            if cross(sub(b, a), sub(c, b)) <= 1e-15 {
                return false; // reflex or degenerate corner
            }
            idx.iter().all(|&j| {
                let p = poly[j];
                p == a || p == b || p == c || !in_triangle(p, a, b, c)
            })
        });
        match ear {
            Some(i) => {
                let n = idx.len();
                out.push([
                    poly[idx[(i + n - 1) % n]],
                    poly[idx[i]],
                    poly[idx[(i + 1) % n]],
                ]);
                idx.remove(i);
            }
            None => break,
        }
    }
    if idx.len() == 3 {
        out.push([poly[idx[0]], poly[idx[1]], poly[idx[2]]]);
    }
    out
}

fn in_triangle(p: Point, a: Point, b: Point, c: Point) -> bool {
    let d1 = cross(sub(b, a), sub(p, a));
    let d2 = cross(sub(c, b), sub(p, b));
    let d3 = cross(sub(a, c), sub(p, c));
    d1 >= 0.0 && d2 >= 0.0 && d3 >= 0.0
}

/// Whether a counter-clockwise polygon is convex (collinear vertices allowed).
pub fn is_convex(poly: &[Point]) -> bool {
    let n = poly.len();
    (0..n).all(|i| {
        let (a, b, c) = (poly[i], poly[(i + 1) % n], poly[(i + 2) % n]);
        cross(sub(b, a), sub(c, b)) >= -1e-15
    })
}

/// Convex pieces of a simple counter-clockwise polygon: its triangles, merged across shared edges
/// while the union stays convex (Hertel-Mehlhorn). Far fewer pieces than triangles, and no internal
/// edge where two pieces could have been one.
pub fn convex_pieces(poly: &[Point]) -> Vec<Vec<Point>> {
    if is_convex(poly) {
        return vec![poly.to_vec()];
    }
    let mut pieces: Vec<Vec<Point>> = triangulate(poly).into_iter().map(|t| t.to_vec()).collect();
    let mut merged = true;
    while merged {
        merged = false;
        'search: for i in 0..pieces.len() {
            for j in i + 1..pieces.len() {
                if let Some(union) = merge_along_shared_edge(&pieces[i], &pieces[j])
                    && is_convex(&union)
                {
                    pieces[i] = union;
                    pieces.remove(j);
                    merged = true;
                    break 'search;
                }
            }
        }
    }
    pieces
}

/// The union of two counter-clockwise polygons sharing one edge (traversed in opposite directions).
fn merge_along_shared_edge(a: &[Point], b: &[Point]) -> Option<Vec<Point>> {
    let (n, m) = (a.len(), b.len());
    for i in 0..n {
        let (p, q) = (a[i], a[(i + 1) % n]);
        for j in 0..m {
            if b[j] == q && b[(j + 1) % m] == p {
                // a up to p, then b's vertices after p around to q (exclusive), then a from q on.
                let mut out = Vec::with_capacity(n + m - 2);
                for k in 0..n {
                    out.push(a[(i + 1 + k) % n]); // starts at q, ends at p
                }
                for k in 2..m {
                    out.push(b[(j + k) % m]); // b after p, up to before q
                }
                return Some(out);
            }
        }
    }
    None
}
