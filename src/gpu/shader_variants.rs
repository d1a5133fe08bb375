//! Every shader thumbgal ships and each set of `#define`s it is built with: the one table that
//! build.rs compiles into SPIR-V (embedded in the binary, in [`all`]'s order) and that the
//! engine looks its pipelines' code up in. The engine names what it needs through the same
//! constants and functions ([`Reduction::passes`], [`descriptor_passes`]), so it cannot ask for
//! a variant that was not compiled. build.rs includes this file (`#[path]`), so it uses nothing
//! but `std`.

use std::fmt;

/// `#define`s of one variant, besides the ABI constants every shader gets.
pub type Defines = &'static [(&'static str, &'static str)];

/// One shader as one pipeline stage is built from it: a file under glsl/ and its `#define`s.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Variant {
    pub file: &'static str,
    pub defines: Vec<(&'static str, &'static str)>,
}

impl Variant {
    fn new(file: &'static str, parts: &[&[(&'static str, &'static str)]]) -> Self {
        Variant { file, defines: parts.concat() }
    }

    /// `file` without defines of its own.
    pub fn plain(file: &'static str) -> Self {
        Variant::new(file, &[])
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.file)?;
        for (i, (name, value)) in self.defines.iter().enumerate() {
            write!(f, "{}{name}={value}", if i == 0 { " with " } else { ", " })?;
        }
        Ok(())
    }
}

pub const VISIBILITY_VERT: &str = "visibility.vert";
pub const VISIBILITY_FRAG: &str = "visibility.frag";
pub const FINALIZE: &str = "finalize.comp";
pub const THUMBNAIL: &str = "thumbnail.comp";
/// The shaders built once, without defines of their own.
const PLAIN: [&str; 4] = [VISIBILITY_VERT, VISIBILITY_FRAG, FINALIZE, THUMBNAIL];

const IDS_FROM_BUFFER: Defines = &[("IDS_FROM_BUFFER", "1")];
const PACKED_TALLIES: Defines = &[("PACKED_TALLIES", "1")];

/// The shaders of one reduction strategy (see `ReductionStrategy` in src/gpu/engine.rs).
pub struct Reduction {
    /// The pixel pass's shader and its own defines.
    pub pixel_shader: &'static str,
    pub pixel_defines: Defines,
    /// Whether the pixel pass (and the descriptor pass beside it) reads the ids from a buffer
    /// (`IDS_FROM_BUFFER`) rather than from the image the raster pass rendered into.
    pub ids_from_buffer: bool,
    /// Defines of the face pass (`reduce_faces.comp`).
    pub face_defines: Defines,
    /// Whether the passes count per-face tallies; those strategies are built with packed
    /// tallies (`PACKED_TALLIES`, up to `PACKED_TALLY_MAX_RESOLUTION`) and without.
    pub face_tallies: bool,
}

const FACE_RUNS: Defines = &[("FACE_RUNS", "1")];

pub const GLOBAL_ATOMICS: Reduction = Reduction {
    pixel_shader: "reduce_pixels.comp",
    pixel_defines: &[("STRATEGY", "STRATEGY_GLOBAL")],
    ids_from_buffer: false,
    face_defines: &[],
    face_tallies: false,
};
pub const SHARED: Reduction = Reduction { pixel_defines: &[("STRATEGY", "STRATEGY_SHARED")], ..GLOBAL_ATOMICS };
pub const SUBGROUP: Reduction = Reduction { pixel_defines: &[("STRATEGY", "STRATEGY_SUBGROUP")], ..GLOBAL_ATOMICS };
pub const FACE_RUNS_IMAGE: Reduction = Reduction {
    pixel_shader: "reduce_face_runs.comp",
    pixel_defines: &[],
    ids_from_buffer: false,
    face_defines: FACE_RUNS,
    face_tallies: true,
};
pub const FACE_RUNS_BUFFER: Reduction = Reduction { ids_from_buffer: true, ..FACE_RUNS_IMAGE };
pub const LAYER_LANES: Reduction = Reduction { pixel_shader: "reduce_layer_lanes.comp", ..FACE_RUNS_IMAGE };
pub const LAYER_TEXELS: Reduction = Reduction {
    pixel_shader: "reduce_layer_texels.comp",
    ids_from_buffer: true,
    face_defines: &[("FACE_RUNS", "1"), ("FACE_TEXELS", "1")],
    ..FACE_RUNS_IMAGE
};
/// Every reduction strategy's shaders.
const REDUCTIONS: [Reduction; 7] =
    [GLOBAL_ATOMICS, SHARED, SUBGROUP, FACE_RUNS_IMAGE, FACE_RUNS_BUFFER, LAYER_LANES, LAYER_TEXELS];

impl Reduction {
    fn ids(&self) -> Defines {
        if self.ids_from_buffer {
            IDS_FROM_BUFFER
        } else {
            &[]
        }
    }

    /// The pixel and face passes, with packed tallies or without (only strategies with face
    /// tallies pack).
    pub fn passes(&self, packed: bool) -> [Variant; 2] {
        let packing = if packed && self.face_tallies { PACKED_TALLIES } else { &[] };
        [
            Variant::new(self.pixel_shader, &[self.pixel_defines, self.ids(), packing]),
            Variant::new("reduce_faces.comp", &[self.face_defines, packing]),
        ]
    }
}

/// The `#define`s that switch the descriptor pass's families on, in the order of the
/// `families` argument of [`descriptor_passes`].
const FAMILY_DEFINES: [&str; 3] = ["DESCRIPTOR_ZERNIKE", "DESCRIPTOR_CONTOUR", "DESCRIPTOR_COLOUR"];

/// The descriptor pass's pixel and finalize shaders for the families on in `families`
/// (Zernike, contour, colour), reading the ids where `reduction`'s pixel pass reads them.
pub fn descriptor_passes(reduction: &Reduction, families: [bool; 3]) -> [Variant; 2] {
    let on: Vec<(&'static str, &'static str)> =
        FAMILY_DEFINES.iter().zip(families).map(|(&name, on)| (name, if on { "1" } else { "0" })).collect();
    ["descriptors.comp", "descriptors_finalize.comp"].map(|file| Variant::new(file, &[reduction.ids(), &on]))
}

/// Every variant, each once: the plain shaders, every strategy's passes with each packing it
/// has, and the descriptor pass for every non-empty set of families with either id source.
pub fn all() -> Vec<Variant> {
    let mut all: Vec<Variant> = PLAIN.iter().map(|&file| Variant::plain(file)).collect();
    let mut add = |variants: [Variant; 2]| {
        for v in variants {
            if !all.contains(&v) {
                all.push(v);
            }
        }
    };
    for reduction in &REDUCTIONS {
        add(reduction.passes(false));
        if reduction.face_tallies {
            add(reduction.passes(true));
        }
    }
    for reduction in &REDUCTIONS {
        for set in 1..8u32 {
            add(descriptor_passes(reduction, [0, 1, 2].map(|bit| set & (1 << bit) != 0)));
        }
    }
    all
}
