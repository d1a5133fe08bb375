//! What a face carries besides its polygon: a material colour, component tags (on the face, on
//! each of its edges and on each of its corners) and the piece of a merged geometry it belongs
//! to. CityEngine keeps these on the mesh of a shape's geometry; here they ride along with the
//! polygons ([`super::geom::Geometry::faces`]), and every operation that keeps, cuts, filters
//! or copies faces carries them (cga_componentTags: "Tag propagation").
//!
//! Tags are hierarchical names (`"Facade.Front"`); a tag query matches a tag when its subtags
//! match the tag's first ones, `?` standing for exactly one subtag and `*` for one or more.

use std::sync::Arc;

/// A set of component tags, sorted and without repeats; shared by the faces that carry it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tags(Option<Arc<[Arc<str>]>>);

/// The tags of a component that has none.
pub static NO_TAGS: Tags = Tags::EMPTY;

impl Tags {
    pub const EMPTY: Tags = Tags(None);

    pub fn is_empty(&self) -> bool {
        self.0.is_none()
    }

    pub fn iter(&self) -> impl Iterator<Item = &Arc<str>> {
        self.0.iter().flat_map(|t| t.iter())
    }

    fn from_sorted(tags: Vec<Arc<str>>) -> Tags {
        if tags.is_empty() {
            Tags(None)
        } else {
            Tags(Some(tags.into()))
        }
    }

    /// These tags and `name`.
    pub fn with(&self, name: &Arc<str>) -> Tags {
        let tags: &[Arc<str>] = self.0.as_deref().unwrap_or(&[]);
        match tags.binary_search(name) {
            Ok(_) => self.clone(),
            Err(at) => {
                let mut tags = tags.to_vec();
                tags.insert(at, name.clone());
                Tags::from_sorted(tags)
            }
        }
    }

    /// The tags of both sets.
    pub fn union(&self, other: &Tags) -> Tags {
        match (&self.0, &other.0) {
            (_, None) => self.clone(),
            (None, _) => other.clone(),
            (Some(a), Some(b)) if Arc::ptr_eq(a, b) => self.clone(),
            (Some(a), Some(b)) => {
                let mut tags: Vec<Arc<str>> = a.iter().chain(b.iter()).cloned().collect();
                tags.sort();
                tags.dedup();
                Tags::from_sorted(tags)
            }
        }
    }

    /// These tags without those `query` matches (`None`: without any).
    pub fn without(&self, query: Option<&str>) -> Tags {
        match query {
            None => Tags(None),
            Some(q) if self.iter().any(|t| query_matches(q, t)) => {
                Tags::from_sorted(self.iter().filter(|t| !query_matches(q, t)).cloned().collect())
            }
            Some(_) => self.clone(),
        }
    }

    /// Whether one of the tags matches `query` (`None`: whether there is any).
    pub fn matches(&self, query: Option<&str>) -> bool {
        match query {
            None => !self.is_empty(),
            Some(q) => self.iter().any(|t| query_matches(q, t)),
        }
    }
}

/// A tag name as `tag` stores it: CGA filters the wildcard characters out.
pub fn tag_name(name: &str) -> Arc<str> {
    Arc::from(name.chars().filter(|c| !matches!(c, '?' | '*')).collect::<String>())
}

/// Whether tag query `query` matches `tag`: its subtags match the tag's first subtags (so
/// `"Facade"` matches `"Facade.Front"`), `?` any one subtag, `*` one or more. An empty query
/// matches every tag.
pub fn query_matches(query: &str, tag: &str) -> bool {
    fn rest(q: &[&str], t: &[&str]) -> bool {
        match q.split_first() {
            None => true,
            Some((&"*", more)) => (1..=t.len()).any(|k| rest(more, &t[k..])),
            Some((first, more)) => match t.split_first() {
                Some((head, tail)) => (*first == "?" || first == head) && rest(more, tail),
                None => false,
            },
        }
    }
    if query.is_empty() {
        return true;
    }
    let q: Vec<&str> = query.split('.').collect();
    let t: Vec<&str> = tag.split('.').collect();
    rest(&q, &t)
}

/// The tags `isTagged` sees on a component (cga_componentTags, op_comp): its own, which for an
/// edge include those of its faces and for a vertex those of its edges and faces; those of its
/// edges (`isTagged(q, e)`); and those of its vertices (`isTagged(q, v)`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ComponentTags {
    pub own: Tags,
    pub by_edges: Tags,
    pub by_vertices: Tags,
}

/// The tags of one corner of a face and of the edge from it to the next corner.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Corner {
    pub vertex: Tags,
    pub edge: Tags,
}

/// What one face of a geometry carries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Face {
    /// The material colour written to the geometry when shapes merged (`inline`): drawn unless
    /// the shape's own colour is set later; `None` draws the shape's colour.
    pub color: Option<[f32; 3]>,
    pub tags: Tags,
    /// One per corner of the polygon, or empty when no corner or edge has a tag.
    pub corners: Vec<Corner>,
    /// Faces of different pieces share no vertices or edges: the shapes `inline` appended.
    pub piece: u32,
}

impl Face {
    /// The tags of edge `i` (from corner `i` to the next).
    pub fn edge_tags(&self, i: usize) -> &Tags {
        self.corners.get(i).map_or(&NO_TAGS, |c| &c.edge)
    }

    pub fn vertex_tags(&self, i: usize) -> &Tags {
        self.corners.get(i).map_or(&NO_TAGS, |c| &c.vertex)
    }

    /// A new face made on this one (an extrusion's top, an offset's ring): its colour, tags and
    /// piece, with corners of its own.
    pub fn derived(&self) -> Face {
        Face { color: self.color, tags: self.tags.clone(), corners: Vec::new(), piece: self.piece }
    }

    /// A face that emanates from edge `i` of this one (an extrusion's side): this face's data
    /// and the edge's tags (cga_componentTags: edge tag propagation).
    pub fn risen_from_edge(&self, i: usize) -> Face {
        Face { tags: self.tags.union(self.edge_tags(i)), ..self.derived() }
    }

    /// This face for its polygon reversed: corner k of the reversed polygon is corner n-1-k, and
    /// its edge runs along edge n-2-k the other way.
    pub fn reversed(&self) -> Face {
        let n = self.corners.len();
        let corners = (0..n)
            .map(|k| Corner {
                vertex: self.corners[n - 1 - k].vertex.clone(),
                edge: self.corners[(2 * n - 2 - k) % n].edge.clone(),
            })
            .collect();
        Face { corners, ..self.derived() }
    }
}

/// The auto-tags an operation gives its faces (cga_componentTags: "Auto-Tags"): `op.role` for
/// each role, made once per operation. An operation's new auto-tags replace those an earlier
/// call of it left.
pub struct AutoTags {
    op: &'static str,
    roles: Vec<(&'static str, Arc<str>)>,
}

impl AutoTags {
    pub fn new(op: &'static str, roles: &[&'static str]) -> AutoTags {
        AutoTags { op, roles: roles.iter().map(|r| (*r, Arc::from(format!("{op}.{r}")))).collect() }
    }

    /// `tags` with this operation's earlier auto-tags replaced by `op.role`.
    pub fn apply(&self, tags: &Tags, role: &str) -> Tags {
        let tag = self.roles.iter().find(|(r, _)| *r == role).map(|(_, t)| t);
        let cleared = tags.without(Some(self.op));
        match tag {
            Some(t) => cleared.with(t),
            None => cleared,
        }
    }

    /// `face` with its role's auto-tag (see [`AutoTags::apply`]).
    pub fn face(&self, face: Face, role: &str) -> Face {
        Face { tags: self.apply(&face.tags, role), ..face }
    }
}

/// The corners of a quad that emanates from edge `i` (corners `i` and `j`) of face `src` and
/// runs back along the edge's copy: the edge itself, the new edges from its ends (which take the
/// ends' vertex tags) and the copy (the edge's tags), as an extrusion's side or an offset's
/// ring: the quad's corners lie at `i`, `j`, `j`'s copy and `i`'s copy.
pub fn quad_corners(src: &Face, i: usize, j: usize) -> Vec<Corner> {
    if src.corners.is_empty() {
        return Vec::new();
    }
    let (vi, vj, e) = (src.vertex_tags(i), src.vertex_tags(j), src.edge_tags(i));
    vec![
        Corner { vertex: vi.clone(), edge: e.clone() },
        Corner { vertex: vj.clone(), edge: vj.clone() },
        Corner { vertex: vj.clone(), edge: e.clone() },
        Corner { vertex: vi.clone(), edge: vi.clone() },
    ]
}

/// Where a corner of a cut polygon comes from: corner `i` of the polygon it was cut from, or a
/// point on edge `i` (from corner `i` to the next).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CornerOrigin {
    Vertex(usize),
    OnEdge(usize),
}

/// The corners of a polygon cut from face `src` (of `n` corners), given where each of its
/// corners comes from: a kept corner keeps its tags; an edge of the cut polygon that runs along
/// an edge of the source keeps that edge's tags; new corners and edges have none.
pub fn cut_corners(src: &Face, n: usize, origins: &[CornerOrigin]) -> Vec<Corner> {
    if src.corners.is_empty() {
        return Vec::new();
    }
    let k = origins.len();
    (0..k)
        .map(|i| {
            let (here, next) = (origins[i], origins[(i + 1) % k]);
            let vertex = match here {
                CornerOrigin::Vertex(v) => src.vertex_tags(v).clone(),
                CornerOrigin::OnEdge(_) => Tags::default(),
            };
            let along = match here {
                CornerOrigin::Vertex(e) | CornerOrigin::OnEdge(e) => {
                    let ends = next == CornerOrigin::Vertex((e + 1) % n) || next == CornerOrigin::OnEdge(e);
                    ends.then_some(e)
                }
            };
            Corner { vertex, edge: along.map_or_else(Tags::default, |e| src.edge_tags(e).clone()) }
        })
        .collect()
}

/// Merges corner `from` into the corner `into` before it, when the vertex between them is
/// dropped as a duplicate: the vertex keeps both corners' tags and the edge is the one that
/// leaves the dropped vertex.
pub fn merge_corner(into: &mut Corner, from: Corner) {
    into.vertex = into.vertex.union(&from.vertex);
    into.edge = from.edge;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_match_subtag_prefixes_with_wildcards() {
        assert!(query_matches("Facade", "Facade"));
        assert!(query_matches("Facade", "Facade.Front"));
        assert!(query_matches("Facade", "Facade.TypeA.Side.Left"));
        assert!(!query_matches("Facade.Front", "Facade"));
        assert!(!query_matches("Fac", "Facade"));
        assert!(query_matches("?.Front", "Facade.Front"));
        assert!(!query_matches("?.Front", "Facade.TypeA.Front"));
        assert!(query_matches("Facade.*.Left", "Facade.TypeA.Side.Left"));
        assert!(!query_matches("Facade.*.Left", "Facade.Left"));
        assert!(query_matches("extrude.side", "extrude.side.outer"));
        assert!(query_matches("", "anything"));
    }

    #[test]
    fn tags_stay_sorted_and_unique() {
        let a = Tags::default().with(&tag_name("b")).with(&tag_name("a")).with(&tag_name("b"));
        assert_eq!(a.iter().map(|t| t.to_string()).collect::<Vec<_>>(), ["a", "b"]);
        let c = a.union(&Tags::default().with(&tag_name("c.x")));
        assert_eq!(c.iter().count(), 3);
        assert_eq!(c.without(Some("c")).iter().count(), 2);
        assert!(c.without(None).is_empty());
        assert_eq!(&*tag_name("a*b?"), "ab");
    }

    #[test]
    fn a_reversed_face_keeps_each_edge_with_its_ends() {
        let t = |s: &str| Tags::default().with(&tag_name(s));
        let corners = ["0", "1", "2", "3"].map(|s| Corner { vertex: t(&format!("v{s}")), edge: t(&format!("e{s}")) });
        let face = Face { corners: corners.to_vec(), ..Face::default() };
        let r = face.reversed();
        // Reversed corners: 3, 2, 1, 0; the edge from 3 to 2 is edge 2, from 0 to 3 edge 3.
        let names = |f: &Face, vertex: bool| -> Vec<String> {
            f.corners
                .iter()
                .map(|c| if vertex { &c.vertex } else { &c.edge })
                .map(|t| t.iter().next().unwrap().to_string())
                .collect()
        };
        assert_eq!(names(&r, true), ["v3", "v2", "v1", "v0"]);
        assert_eq!(names(&r, false), ["e2", "e1", "e0", "e3"]);
        assert_eq!(r.reversed(), face);
    }
}
