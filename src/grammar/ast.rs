//! The syntax tree of a rule file, after name resolution (see `check.rs`).

use super::diag::Diag;
pub use super::diag::Span;
use std::collections::HashMap;

#[derive(Clone, Debug, PartialEq)]
pub enum Lit {
    Num(f64),
    /// Shared with every value evaluated from it, so evaluating a literal allocates nothing.
    Str(std::sync::Arc<str>),
    Bool(bool),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Rem,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
    And,
    Or,
    /// An element-wise comparison (`.==` etc.): the comparison applied to each element, giving
    /// a `bool[]`; the plain comparisons compare whole arrays.
    Each(Cmp),
}

/// The comparison of an element-wise operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cmp {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

impl Cmp {
    /// The plain operator applied to each element.
    pub fn op(self) -> BinOp {
        match self {
            Cmp::Eq => BinOp::Eq,
            Cmp::Ne => BinOp::Ne,
            Cmp::Lt => BinOp::Lt,
            Cmp::Le => BinOp::Le,
            Cmp::Gt => BinOp::Gt,
            Cmp::Ge => BinOp::Ge,
        }
    }
}

impl BinOp {
    pub fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
            BinOp::Rem => "%",
            BinOp::Eq => "==",
            BinOp::Ne => "!=",
            BinOp::Lt => "<",
            BinOp::Le => "<=",
            BinOp::Gt => ">",
            BinOp::Ge => ">=",
            BinOp::And => "&&",
            BinOp::Or => "||",
            BinOp::Each(Cmp::Eq) => ".==",
            BinOp::Each(Cmp::Ne) => ".!=",
            BinOp::Each(Cmp::Lt) => ".<",
            BinOp::Each(Cmp::Le) => ".<=",
            BinOp::Each(Cmp::Gt) => ".>",
            BinOp::Each(Cmp::Ge) => ".>=",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnOp {
    Neg,
    Not,
}

/// Values a rule can read from the shape it runs on (or, for `initialShape.*`, from the start shape).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Builtin {
    ScopeSx,
    ScopeSy,
    ScopeSz,
    ScopeTx,
    ScopeTy,
    ScopeTz,
    ScopeRx,
    ScopeRy,
    ScopeRz,
    ScopeElevation,
    SplitIndex,
    SplitTotal,
    CompIndex,
    CompTotal,
    GeometryArea,
    GeometryHeight,
    GeometryVertices,
    GeometryEdges,
    GeometryFaces,
    GeometryConcave,
    /// `geometry.nHoles`: faces here have no holes.
    GeometryHoles,
    UvMin,
    UvMax,
    /// `geometry.volume`.
    GeometryVolume,
    /// `comp.sel`: the selector that chose the current face in the last `comp`.
    CompSel,
    InitialOriginX,
    InitialOriginY,
    InitialOriginZ,
    InitialName,
    /// The start rule's name.
    InitialStartRule,
    /// `pivot.px|py|pz`: the pivot's origin relative to the initial shape's, in its frame.
    PivotPosition(usize),
    /// `pivot.ox|oy|oz`: the pivot's rotation about x, then y, then z, in degrees.
    PivotAngle(usize),
    /// `trim.horizontal` (0), `trim.vertical` (1): whether those trim planes apply.
    TrimSwitch(usize),
    /// A selector word in a selector expression (`top || front`): whether the component it is
    /// evaluated on is one it selects.
    Selects(Selector),
    ColorR,
    ColorG,
    ColorB,
    ColorHex,
    /// Another `material.*` attribute, by its index in [`super::material::attributes`].
    Material(u16),
    Seedian,
    /// `getTreeKey`: the shape's path in the shape tree.
    TreeKey,
}

impl Builtin {
    pub fn from_name(name: &str) -> Option<Builtin> {
        Some(match name {
            "scope.sx" => Builtin::ScopeSx,
            "scope.sy" => Builtin::ScopeSy,
            "scope.sz" => Builtin::ScopeSz,
            "scope.tx" => Builtin::ScopeTx,
            "scope.ty" => Builtin::ScopeTy,
            "scope.tz" => Builtin::ScopeTz,
            "scope.rx" => Builtin::ScopeRx,
            "scope.ry" => Builtin::ScopeRy,
            "scope.rz" => Builtin::ScopeRz,
            "scope.elevation" => Builtin::ScopeElevation,
            "split.index" => Builtin::SplitIndex,
            "split.total" => Builtin::SplitTotal,
            "comp.index" => Builtin::CompIndex,
            "comp.total" => Builtin::CompTotal,
            "geometry.area" => Builtin::GeometryArea,
            "geometry.height" => Builtin::GeometryHeight,
            "geometry.nVertices" => Builtin::GeometryVertices,
            "geometry.nEdges" => Builtin::GeometryEdges,
            "geometry.nFaces" => Builtin::GeometryFaces,
            "geometry.isConcave" => Builtin::GeometryConcave,
            "geometry.nHoles" => Builtin::GeometryHoles,
            // Texture coordinates are the scope extent mapped to [0, 1] (see `split(u|v)`).
            "geometry.uMin" | "geometry.vMin" => Builtin::UvMin,
            "geometry.uMax" | "geometry.vMax" => Builtin::UvMax,
            "geometry.volume" => Builtin::GeometryVolume,
            "comp.sel" => Builtin::CompSel,
            "initialShape.origin.px" | "initialShape.origin.ox" => Builtin::InitialOriginX,
            "initialShape.origin.py" | "initialShape.origin.oy" => Builtin::InitialOriginY,
            "initialShape.origin.pz" | "initialShape.origin.oz" => Builtin::InitialOriginZ,
            "initialShape.name" | "uid" => Builtin::InitialName,
            "initialShape.startRule" => Builtin::InitialStartRule,
            "pivot.px" => Builtin::PivotPosition(0),
            "pivot.py" => Builtin::PivotPosition(1),
            "pivot.pz" => Builtin::PivotPosition(2),
            "pivot.ox" => Builtin::PivotAngle(0),
            "pivot.oy" => Builtin::PivotAngle(1),
            "pivot.oz" => Builtin::PivotAngle(2),
            "trim.horizontal" => Builtin::TrimSwitch(0),
            "trim.vertical" => Builtin::TrimSwitch(1),
            "material.color.r" => Builtin::ColorR,
            "material.color.g" => Builtin::ColorG,
            "material.color.b" => Builtin::ColorB,
            "material.color.rgb" => Builtin::ColorHex,
            "seedian" => Builtin::Seedian,
            "getTreeKey" => Builtin::TreeKey,
            _ => Builtin::Material(super::material::index(name.strip_prefix("material.")?)? as u16),
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Func {
    Rand,
    Floor,
    Ceil,
    Round,
    Rint,
    Min,
    Max,
    Abs,
    Sqrt,
    Pow,
    Exp,
    Ln,
    Log10,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Atan2,
    Fract,
    Sign,
    IsNan,
    IsInf,
    /// `p(x)`: true with probability x.
    P,
    Str,
    Float,
    Bool,
    Len,
    Find,
    Substring,
    Count,
    ListSize,
    ListItem,
    ListRandom,
    /// `listRange(list, from, to)`: items from..to (to excluded) of a `;`-list.
    ListRange,
    ColorRamp,
    FileRandom,
    FileExists,
    /// `geometry.area(selector)`: area of the faces the component selector picks.
    AreaOf,
    /// `geometry.isRectangular(tolerance)`.
    IsRectangular,
    /// `geometry.volume()`, the call form of the built-in.
    Volume,
    /// `geometry.angle(maxSlope)`: the steepest face's slope against the horizontal, degrees.
    Angle,
    /// `fileSearch(pattern)`: the files that match, as a `;`-list.
    FileSearch,
    /// `touches`, `inside`, `overlaps`: occlusion queries against other shapes.
    Occlusion,
    /// `contextCount(target, label)`: labelled shapes around; `label` is not kept, so none.
    ContextCount,
    /// `contextCompare(target, label, comparisonType)`: the shape's rank among the labelled shapes.
    ContextCompare,
    /// `edgeAttr.getFloat|getString|getBool(name)`: an edge attribute of the initial shape.
    EdgeAttr(ElemKind),
    /// `minimumDistance(target, label)`: to the nearest labelled shape; none, so CGA's infinity.
    MinimumDistance,
    /// `colorHSVToHex(h, s, v)`, `colorRGBToHex(r, g, b)`.
    HsvToHex,
    RgbToHex,
    /// `colorHSVOToHex(h, s, v, o)`: `#rrggbbaa`.
    HsvoToHex,
    /// `colorHexToH|S|V(hex)`: one HSV channel of a colour.
    HexToHsv(usize),
    /// `print(x)` as a function: `x` (the output is not shown).
    PrintValue,
    /// `size(array)`: the number of elements.
    Size,
    NRows,
    NColumns,
    /// `index(array, value)`: the first element equal to value, or -1.
    IndexOf,
    /// `findFirst(array, value)` or `findFirst(string, match)`: the first position, or -1.
    FindFirst,
    /// A library function of argument values alone (`replace`, `listIndex`, `sum`, ...).
    Util(super::library::Util),
    /// `geometry.du(uvSet, uvSpace|unitSpace)` (false), `geometry.dv(...)` (true): the shape's
    /// extent along u or v, as `split(u|v)` reads it.
    UvExtent(bool),
    /// `geometry.isOriented(selector)`: whether a face is classified by the selector.
    IsOriented,
    /// `geometry.isPlanar(tolerance)`: whether every face lies in one plane.
    IsPlanar,
    /// `geometry.isClosedSurface()`.
    IsClosed,
    /// `geometry.isInstanced()`.
    IsInstanced,
    /// `geometry.boundaryLength()`: the length of the edges that belong to one face only.
    BoundaryLength,
    /// `imageInfo(path, sx|sy)`: an image's width or height in pixels (0 if unreadable).
    ImageInfo,
    /// `assetInfo(path, sx|sy|sz|tx|ty|tz)`: an asset's size or its bounding box's low corner.
    AssetInfo,
    /// `assetBestSize`, `assetApproxSize`, `assetBestRatio`, `assetApproxRatio`, `assetFitSize`:
    /// the asset of a search that best fits the scope (`ratio`: in proportions; `approx`: one of
    /// the n best, drawn from the shape's stream; `fit`: only assets that fit inside).
    AssetChoice {
        ratio: bool,
        approx: bool,
        fit: bool,
    },
    /// `imageBestRatio(query, axes)`, `imageApproxRatio(query, axes, n)`: the image of a search
    /// whose proportions (width to height) best fit the scope's along the two axes.
    ImageChoice {
        approx: bool,
    },
    /// `assetsSortSize(files, axes, maxScaleError)`, `assetsSortRatio(files, axes)`,
    /// `imagesSortRatio(files, axes)`: the files sorted best fit first (a list, or an array if
    /// given one); a maximum scale error above 0 keeps those within it.
    SortFiles {
        ratio: bool,
        images: bool,
    },
    /// `readStringTable(path)` (false), `readFloatTable(path)` (true): a CSV file as a 2-D array.
    ReadTable(bool),
    /// `readTextFile(path)`: a text file's content.
    ReadTextFile,
    /// `convert(x|y|z, from, to, pos|orient, x, y, z)` or `convert(from, to, pos|orient, [x, y, z])`:
    /// a position or orientation in another coordinate system.
    Convert,
    /// `getTreeKey()`, the call form of the built-in.
    TreeKey,
    /// `assetNamingInfo(path, g|m)` (a `;`-list), `assetNamingInfos(path, g|m)` (`true`: an
    /// array): an asset's group or material names.
    AssetNamingInfo(bool),
    /// `assetMetadata(path, key, default)`: a value of the asset's metadata, or the default.
    AssetMetadata,
    /// `getGeoCoord(X|Y|lon|lat)`: the scope origin's geographic coordinates.
    GeoCoord,
    /// `sel(text)`: the selector `text` names; selectors are their names here (and `set`
    /// takes `sel(...)` as its target, see [`SetTarget::Selected`]).
    Sel,
    /// `isTagged(query)`, `isTagged(query, e|v)`: whether the component a selector is evaluated on
    /// has a tag the query matches (with `e` or `v`: one of its edges or vertices has).
    IsTagged,
    /// `geometry.tags(query, components)`: the geometry's tags, sorted.
    Tags,
    /// `geometry.hasTags(query, components)`.
    HasTags,
    /// `getMaterial(used|shape|geometry, changed|all)`: a material as a table of (name, value).
    GetMaterial,
    /// `readMaterial(path)`: a `.cgamat` or `.mtl` file's material, as `getMaterial` gives one.
    ReadMaterial,
    /// `geometry.materials()`: a name per material of the geometry.
    Materials,
    /// `geometry.groups()`: the geometry's group names.
    Groups,
    /// `geometry.hasUVs(uvSet)`.
    HasUvs,
}

impl Func {
    pub fn from_name(name: &str) -> Option<Func> {
        Some(match name {
            "rand" => Func::Rand,
            "floor" => Func::Floor,
            "ceil" => Func::Ceil,
            "round" => Func::Round,
            "rint" => Func::Rint,
            "min" => Func::Min,
            "max" => Func::Max,
            "abs" => Func::Abs,
            "sqrt" => Func::Sqrt,
            "pow" => Func::Pow,
            "exp" => Func::Exp,
            "ln" => Func::Ln,
            "log10" => Func::Log10,
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            "asin" => Func::Asin,
            "acos" => Func::Acos,
            "atan" => Func::Atan,
            "atan2" => Func::Atan2,
            "fract" => Func::Fract,
            "sign" => Func::Sign,
            "isnan" => Func::IsNan,
            "isinf" => Func::IsInf,
            "p" => Func::P,
            "str" => Func::Str,
            "float" => Func::Float,
            "bool" => Func::Bool,
            "len" => Func::Len,
            "find" => Func::Find,
            "substring" => Func::Substring,
            "count" => Func::Count,
            "listSize" => Func::ListSize,
            "listItem" => Func::ListItem,
            "listRandom" => Func::ListRandom,
            "listRange" => Func::ListRange,
            "colorRamp" => Func::ColorRamp,
            "fileRandom" => Func::FileRandom,
            "fileExists" => Func::FileExists,
            "geometry.area" => Func::AreaOf,
            "geometry.isRectangular" => Func::IsRectangular,
            "geometry.volume" => Func::Volume,
            "geometry.angle" => Func::Angle,
            "fileSearch" => Func::FileSearch,
            "touches" | "inside" | "overlaps" => Func::Occlusion,
            "contextCount" => Func::ContextCount,
            "contextCompare" => Func::ContextCompare,
            "edgeAttr.getFloat" => Func::EdgeAttr(ElemKind::Float),
            "edgeAttr.getString" => Func::EdgeAttr(ElemKind::String),
            "edgeAttr.getBool" => Func::EdgeAttr(ElemKind::Bool),
            "minimumDistance" => Func::MinimumDistance,
            "colorHSVToHex" => Func::HsvToHex,
            "colorHSVOToHex" => Func::HsvoToHex,
            "colorRGBToHex" => Func::RgbToHex,
            "colorHexToH" => Func::HexToHsv(0),
            "colorHexToS" => Func::HexToHsv(1),
            "colorHexToV" => Func::HexToHsv(2),
            "print" => Func::PrintValue,
            "size" => Func::Size,
            "nRows" => Func::NRows,
            "nColumns" => Func::NColumns,
            "index" => Func::IndexOf,
            "findFirst" => Func::FindFirst,
            "convert" => Func::Convert,
            "imageInfo" => Func::ImageInfo,
            "assetInfo" => Func::AssetInfo,
            "assetBestSize" => Func::AssetChoice { ratio: false, approx: false, fit: false },
            "assetApproxSize" => Func::AssetChoice { ratio: false, approx: true, fit: false },
            "assetBestRatio" => Func::AssetChoice { ratio: true, approx: false, fit: false },
            "assetApproxRatio" => Func::AssetChoice { ratio: true, approx: true, fit: false },
            "assetFitSize" => Func::AssetChoice { ratio: false, approx: false, fit: true },
            "imageBestRatio" => Func::ImageChoice { approx: false },
            "assetsSortSize" => Func::SortFiles { ratio: false, images: false },
            "assetsSortRatio" => Func::SortFiles { ratio: true, images: false },
            "imagesSortRatio" => Func::SortFiles { ratio: true, images: true },
            "imageApproxRatio" => Func::ImageChoice { approx: true },
            "geometry.du" => Func::UvExtent(false),
            "geometry.dv" => Func::UvExtent(true),
            "geometry.isOriented" => Func::IsOriented,
            "geometry.isPlanar" => Func::IsPlanar,
            "geometry.isClosedSurface" => Func::IsClosed,
            "geometry.isInstanced" => Func::IsInstanced,
            "geometry.boundaryLength" => Func::BoundaryLength,
            "readStringTable" => Func::ReadTable(false),
            "readFloatTable" => Func::ReadTable(true),
            "readTextFile" => Func::ReadTextFile,
            "getTreeKey" => Func::TreeKey,
            "assetNamingInfo" => Func::AssetNamingInfo(false),
            "assetNamingInfos" => Func::AssetNamingInfo(true),
            "assetMetadata" => Func::AssetMetadata,
            "sel" => Func::Sel,
            "getGeoCoord" => Func::GeoCoord,
            "isTagged" => Func::IsTagged,
            "geometry.tags" => Func::Tags,
            "geometry.hasTags" => Func::HasTags,
            "getMaterial" => Func::GetMaterial,
            "readMaterial" => Func::ReadMaterial,
            "geometry.materials" => Func::Materials,
            "geometry.groups" => Func::Groups,
            "geometry.hasUVs" => Func::HasUvs,
            _ => return super::library::Util::from_name(name).map(Func::Util),
        })
    }

    /// Accepted argument counts (inclusive range).
    pub fn arity(self) -> (usize, usize) {
        match self {
            Func::Rand => (0, 2),
            Func::Min
            | Func::Max
            | Func::Pow
            | Func::Atan2
            | Func::Count
            | Func::ListItem
            | Func::ColorRamp
            | Func::IndexOf
            | Func::FindFirst => (2, 2),
            Func::Find => (2, 3),
            Func::Substring | Func::ListRange | Func::HsvToHex | Func::RgbToHex => (3, 3),
            Func::ContextCount | Func::MinimumDistance => (2, 2),
            Func::ContextCompare => (3, 3),
            Func::EdgeAttr(_) => (1, 1),
            Func::AreaOf | Func::Occlusion => (0, 2),
            Func::IsRectangular => (0, 1),
            Func::Volume | Func::TreeKey => (0, 0),
            Func::Util(u) => u.arity(),
            Func::HsvoToHex => (4, 4),
            Func::Convert => (4, 7),
            Func::UvExtent(_) => (0, 2),
            Func::ImageInfo | Func::AssetInfo | Func::AssetNamingInfo(_) => (2, 2),
            Func::AssetMetadata => (3, 3),
            Func::Sel | Func::GeoCoord => (1, 1),
            Func::AssetChoice { approx: true, .. } | Func::ImageChoice { approx: true } => (3, 3),
            Func::ImageChoice { .. } => (2, 2),
            Func::SortFiles { ratio: false, .. } => (2, 3),
            Func::SortFiles { .. } => (2, 2),
            Func::AssetChoice { .. } => (2, 2),
            Func::IsPlanar => (0, 1),
            Func::IsTagged => (1, 2),
            Func::Tags | Func::HasTags => (0, 2),
            Func::GetMaterial => (2, 2),
            Func::Materials | Func::Groups => (0, 0),
            Func::HasUvs => (0, 1),
            Func::IsClosed | Func::BoundaryLength | Func::IsInstanced => (0, 0),
            _ => (1, 1),
        }
    }

    /// Whether argument `i` of `n` is a selector word when it is a bare name (`geometry.area(bottom)`,
    /// `touches(intra)`, `convert(x, scope, world, pos, ...)`), not a name to resolve.
    pub fn word_arg(self, i: usize, n: usize) -> bool {
        match self {
            Func::AreaOf
            | Func::Occlusion
            | Func::Angle
            | Func::ContextCount
            | Func::MinimumDistance
            | Func::IsOriented => true,
            Func::UvExtent(_) => i == 1,
            Func::ImageInfo | Func::AssetInfo | Func::AssetNamingInfo(_) | Func::SortFiles { .. } => i == 1,
            Func::IsTagged | Func::Tags | Func::HasTags => i == 1,
            Func::GetMaterial | Func::GeoCoord => true,
            Func::ContextCompare => i != 1,
            Func::Convert => i + if n == 7 { 3 } else { 1 } < n,
            _ => false,
        }
    }
}

/// What a call refers to; filled in by the checker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Callee {
    Unresolved,
    Builtin(Func),
    /// A user function, by index into `File::funcs`.
    User(usize),
}

/// What a name in an expression refers to; filled in by the checker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Var {
    Unresolved,
    Attr(usize),
    Const(usize),
    Param(usize),
    Builtin(Builtin),
    /// A user function without parameters (`getHeight = ...`), called each time it is read.
    Func(usize),
}

#[derive(Clone, Debug, PartialEq)]
pub enum ExprKind {
    Lit(Lit),
    Name(String, Var),
    Unary(UnOp, Box<Expr>),
    Binary(BinOp, Box<Expr>, Box<Expr>),
    Call(String, Callee, Vec<Expr>),
    /// `case c : a ... else : b` as a value.
    Cases(Vec<(Expr, Expr)>, Box<Expr>),
    /// `p% : a ... else : b` as a value; percentages.
    Stochastic(Vec<(Expr, Expr)>, Box<Expr>),
    /// A CGA expression this engine does not evaluate: an error with this message if evaluated.
    Unsupported(String),
    /// An array literal `[a, b ; c, d]`: rows separated by `;`, each a list of items.
    Array(Vec<Vec<ArrayItem>>),
    /// `a[i]` or `a[i, j]`; an index may be a range (`a[1:3, 0]`), which selects several.
    Index(Box<Expr>, Vec<ArrayItem>),
    /// The comp function `comp(f|fe|e) { sel : value | ... }`: one value per component.
    CompFn(CompFnKind, Vec<CompFnPart>),
    /// `with (x := a  y := b) = body` of a function, attribute or constant: the locals are
    /// evaluated in order, each seeing the ones before, and read as further parameters.
    With(Vec<(String, Expr)>, Box<Expr>),
}

/// One item of an array literal or index: a value, or an inclusive range `from:to` or
/// `from:step:to`.
#[derive(Clone, Debug, PartialEq)]
pub enum ArrayItem {
    Value(Expr),
    Range(Expr, Option<Expr>, Expr),
}

/// The components `comp` and the comp function iterate: faces (`f`), the edges of each face
/// (`fe`), each edge once (`e`), or each vertex once (`v`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompFnKind {
    Faces,
    FaceEdges,
    Edges,
    Vertices,
}

/// `sel : value` (or, `combine`, `sel = value`: evaluated once on the selected components
/// together) in the comp function.
#[derive(Clone, Debug, PartialEq)]
pub struct CompFnPart {
    pub sel: CompSel,
    /// The selector's text, which `comp.sel` reads.
    pub name: std::sync::Arc<str>,
    pub value: Expr,
    pub combine: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    pub kind: ExprKind,
    pub span: Span,
}

/// How a size or transform argument relates to the scope: `s` absolute, `'s` relative, `~s` floating.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SizeKind {
    Abs,
    Rel,
    Float,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Arg {
    pub kind: SizeKind,
    pub expr: Expr,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        self as usize
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selector {
    Front,
    Back,
    Left,
    Right,
    Top,
    Bottom,
    Side,
    Vertical,
    Horizontal,
    /// Faces neither horizontal nor vertical.
    Aslant,
    /// Faces pointing downwards but not horizontal (`nutant`).
    Nutant,
    All,
    /// The faces an `offset` made from its inset polygon, and its ring.
    Inside,
    Border,
    /// Face number n.
    Index(usize),
    /// `object.*`, `world.*` and `street.*`: classified in the initial shape's frame (see
    /// [`Selector::from_name`]).
    Start(StartSel),
    /// `eave`, `hip`, `valley`, `ridge`: edges of a roof.
    Roof(RoofEdge),
    /// `setback`'s `remainder`: what is left when the selected edges are set back.
    Remainder,
}

/// The directions `object.*`, `world.*` and `street.*` select. Every start shape here is
/// world-aligned with its first (street) edge on its +z side, so the object, world and street
/// frames coincide: `street.front` = `world.south` = `object.front` faces +z.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StartSel {
    Front,
    Back,
    Left,
    Right,
    Top,
    Bottom,
    /// Every face that is not top or bottom.
    Side,
    /// `nonStreetSide`: the sides that do not face the street (back, left, right).
    NonStreet,
}

/// Esri's roof-edge selectors, which select edges only (`comp(e)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoofEdge {
    /// A horizontal edge at the bottom of a sloped face.
    Eave,
    /// A sloped edge where two sloped faces meet convexly.
    Hip,
    /// A sloped edge where two sloped faces meet concavely.
    Valley,
    /// A horizontal edge at the top of the two sloped faces that meet there.
    Ridge,
}

impl Selector {
    /// Esri's selectors. `object.*` classifies in the initial shape's frame, `world.*` in the
    /// world's (`south` +z, `north` −z, `east` +x, `west` −x, `up`, `down`), `street.*` by the
    /// initial shape's first edge, whose outward side is the street (`front`, `back`, `left` and
    /// `right` as seen from the street).
    pub fn from_name(name: &str) -> Option<Selector> {
        let start = match name {
            "object.front" | "world.south" | "street.front" | "streetSide" => Some(StartSel::Front),
            "nonStreetSide" | "noStreetSide" => Some(StartSel::NonStreet),
            "object.back" | "world.north" | "street.back" => Some(StartSel::Back),
            "object.left" | "world.west" | "street.left" => Some(StartSel::Left),
            "object.right" | "world.east" | "street.right" => Some(StartSel::Right),
            "object.top" | "world.up" => Some(StartSel::Top),
            "object.bottom" | "world.down" => Some(StartSel::Bottom),
            "object.side" | "world.side" | "street.side" => Some(StartSel::Side),
            _ => None,
        };
        if let Some(s) = start {
            return Some(Selector::Start(s));
        }
        Some(match name {
            "front" => Selector::Front,
            "back" => Selector::Back,
            "left" => Selector::Left,
            "right" => Selector::Right,
            "top" => Selector::Top,
            "bottom" => Selector::Bottom,
            "side" => Selector::Side,
            "vertical" => Selector::Vertical,
            "horizontal" => Selector::Horizontal,
            "aslant" => Selector::Aslant,
            "nutant" => Selector::Nutant,
            "all" => Selector::All,
            "inside" => Selector::Inside,
            "border" => Selector::Border,
            "eave" => Selector::Roof(RoofEdge::Eave),
            "hip" => Selector::Roof(RoofEdge::Hip),
            "valley" => Selector::Roof(RoofEdge::Valley),
            "ridge" => Selector::Roof(RoofEdge::Ridge),
            _ => return None,
        })
    }
}

/// A `comp(f)` selector: a named one (or a literal index), or an expression evaluated on each
/// component: a number selects the component of that index, a boolean (a logical selector
/// expression, `isTagged(...)`) the components where it is true.
#[derive(Clone, Debug, PartialEq)]
pub enum CompSel {
    Sel(Selector),
    Expr(Expr),
}

/// One part of `comp(f)`: `sel : body` (each selected face is a shape) or `sel = body` (all
/// selected faces form one shape, `combine`). `name` is the selector's text, which `comp.sel` reads.
#[derive(Clone, Debug, PartialEq)]
pub struct CompPart {
    pub sel: CompSel,
    pub name: std::sync::Arc<str>,
    pub combine: bool,
    pub body: Seq,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoofKind {
    Gable,
    Hip,
    Shed,
    Pyramid,
    /// `roofRidge`: one ridge along the scope's x, two planes over the whole polygon.
    Ridge,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OffsetPart {
    Inside,
    Border,
}

/// One part of `innerRectangle`: the rectangle (`shape`) or the rest (`remainder`); with
/// `combine` (`=`), all its polygons form one shape, else each is a shape.
#[derive(Clone, Debug, PartialEq)]
pub struct InnerPart {
    pub remainder: bool,
    pub combine: bool,
    pub body: Seq,
}

#[derive(Clone, Debug, PartialEq)]
pub enum SplitItem {
    /// `size : body`, or in `splitAndSetbackPerimeter` `size : depth : body`.
    Part {
        size: Arg,
        depth: Option<Expr>,
        body: Seq,
    },
    Repeat(Vec<SplitItem>, Span),
}

/// What a `split` cuts along: a scope axis, or a texture direction (`split(u|v, uvSpace|unitSpace,
/// uvSet)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplitAxis {
    Scope(Axis),
    /// `v` false for `u`; `normalized` for `uvSpace`, whose sizes are in texture units (the
    /// shape's extent along the direction is 1), else metres along it (`unitSpace`).
    Uv {
        v: bool,
        normalized: bool,
    },
}

/// Where a gaussian `scatter` centres its points: the scope's centre or the middle of one of its
/// sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScatterMean {
    Center,
    Side(Axis, bool),
}

/// Which way `extrude` grows: along the shape's normal, or along a world axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtrudeAxis {
    Normal,
    World(Axis),
}

/// The coordinate system of `translate` and `rotate`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    Scope,
    /// The shape's pivot (see `geom::Pivot`).
    Pivot,
    /// The world's frame, which is also the object's here.
    World,
}

/// The point `r` rotates about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pivot {
    ScopeOrigin,
    ScopeCenter,
}

/// Which Boolean operation `union`, `subtract` or `intersect` is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoolOp {
    Union,
    Subtract,
    Intersect,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Primitive {
    Cube,
    Quad,
    Disk,
    Cylinder,
    Cone,
    Sphere,
}

/// How `alignScopeToGeometry` picks the edge its x-axis follows.
#[derive(Clone, Debug, PartialEq)]
pub enum EdgeChoice {
    Index(Expr),
    Longest,
    Shortest,
}

/// The part of a shape `set` writes.
#[derive(Clone, Debug, PartialEq)]
pub enum SetTarget {
    /// An attribute, resolved by the checker to its declaration.
    Attr(String, Var),
    /// `material.color.r|g|b`: one channel of the shape's colour.
    ColorChannel(usize),
    /// `material.color.rgb`, or `material.color`: the whole colour as `#rrggbb`.
    ColorHex,
    /// `scope.tx|ty|tz`: one coordinate of the scope's origin (the geometry moves with it).
    ScopeOrigin(Axis),
    /// `scope.sx|sy|sz`: one size of the scope, as `s` sets it.
    ScopeSize(Axis),
    /// `scope.rx|ry|rz`: one angle of the scope's rotation, as `scope.r*` reads it.
    ScopeAngle(Axis),
    /// `trim.horizontal` (0) or `trim.vertical` (1): whether those trim planes apply.
    Trim(usize),
    /// Another material attribute (`material.opacity`, `material.colormap`, ...), by its name
    /// without `material.`: kept as a value, for `getMaterial`.
    Material(String),
    /// `pivot.px|py|pz` (relative to the initial shape's origin) or `pivot.ox|oy|oz`.
    PivotPosition(Axis),
    PivotAngle(Axis),
    /// `set(sel(text), value)`: the target `text` names when the operation runs.
    Selected(Expr),
}

impl SetTarget {
    /// The target a `set` name gives: a shape attribute, or an attribute resolved later; `None`
    /// for the settings that only change appearance (`material.*` attributes
    /// CityEngine does not have, `comp.*`), which are skipped.
    pub fn named(name: &str) -> Option<SetTarget> {
        Some(match name {
            "material.color.r" => SetTarget::ColorChannel(0),
            "material.color.g" => SetTarget::ColorChannel(1),
            "material.color.b" => SetTarget::ColorChannel(2),
            "material.color.rgb" | "material.color" => SetTarget::ColorHex,
            "scope.tx" => SetTarget::ScopeOrigin(Axis::X),
            "scope.ty" => SetTarget::ScopeOrigin(Axis::Y),
            "scope.tz" => SetTarget::ScopeOrigin(Axis::Z),
            "scope.sx" => SetTarget::ScopeSize(Axis::X),
            "scope.sy" => SetTarget::ScopeSize(Axis::Y),
            "scope.sz" => SetTarget::ScopeSize(Axis::Z),
            "scope.rx" => SetTarget::ScopeAngle(Axis::X),
            "scope.ry" => SetTarget::ScopeAngle(Axis::Y),
            "scope.rz" => SetTarget::ScopeAngle(Axis::Z),
            "pivot.px" => SetTarget::PivotPosition(Axis::X),
            "pivot.py" => SetTarget::PivotPosition(Axis::Y),
            "pivot.pz" => SetTarget::PivotPosition(Axis::Z),
            "pivot.ox" => SetTarget::PivotAngle(Axis::X),
            "pivot.oy" => SetTarget::PivotAngle(Axis::Y),
            "pivot.oz" => SetTarget::PivotAngle(Axis::Z),
            "trim.horizontal" => SetTarget::Trim(0),
            "trim.vertical" => SetTarget::Trim(1),
            t if t.strip_prefix("material.").and_then(super::material::kind).is_some() => {
                SetTarget::Material(t["material.".len()..].to_owned())
            }
            t if t.starts_with("material.") || t.starts_with("comp.") => return None,
            _ => SetTarget::Attr(name.to_owned(), Var::Unresolved),
        })
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    Extrude(ExtrudeAxis, Expr),
    /// `split(axis)`, or with `area` `splitArea(axis)`, whose sizes are areas: the cuts fall
    /// where the parts have those areas.
    Split {
        axis: SplitAxis,
        area: bool,
        items: Vec<SplitItem>,
    },
    /// `splitAndSetbackPerimeter(offset[, firstEdge, edgeMask]) { size : depth : ... }
    /// { remainder : ... }`: the perimeter split as `split` splits a length, each section set
    /// back by its depth (see `perimeter.rs`).
    SplitPerimeter {
        offset: Arg,
        /// The first face edge and the bool array of selected face edges.
        edges: Option<(Expr, Expr)>,
        items: Vec<SplitItem>,
        remainder: Seq,
    },
    /// `comp(f)`, `comp(e)`, `comp(fe)` or `comp(v)`.
    Comp {
        kind: CompFnKind,
        parts: Vec<CompPart>,
    },
    /// `insertAlongUV(uvSet, path, height, ...)`: the asset laid over the shape's texture space,
    /// its x across u, its z across -v, its y `height` high.
    InsertAlongUv {
        path: Expr,
        height: Expr,
    },
    /// `modify(f|e|fe|v) { selector : operations | ... }`: the selected components derived at
    /// once and put back into the current shape's geometry in their place (the rest as it is).
    Modify {
        kind: CompFnKind,
        parts: Vec<CompPart>,
    },
    /// `setback(d) { selector : ... | remainder : ... }`: the edges the selectors pick move
    /// inwards by d; each selector's part gets its edges' strips.
    Setback {
        distance: Expr,
        parts: Vec<CompPart>,
    },
    /// `setbackToArea(area, [minDistances, [maxDistances,]] [uvSet]) { ... }`: a `setback` of
    /// the selected edges by the distance (added to each edge's minimum, up to its maximum)
    /// that leaves the remainder that area; `bounds` are the arguments after the area.
    SetbackToArea {
        area: Expr,
        bounds: Vec<Expr>,
        parts: Vec<CompPart>,
    },
    /// `parts` is `None` for a bare `offset(d)`, which keeps inside and border together;
    /// `keep` is the part `offset(d, inside|border)` keeps.
    Offset {
        distance: Expr,
        keep: Option<OffsetPart>,
        parts: Option<Vec<(OffsetPart, Seq)>>,
    },
    /// Angle, then the overhang arguments Esri's roof operations take.
    /// The slope (an angle, or with `by_height` the roof's height), then the overhang arguments
    /// Esri's roof operations take.
    Roof {
        kind: RoofKind,
        by_height: bool,
        slope: Expr,
        rest: Vec<Expr>,
    },
    Translate {
        abs: bool,
        frame: Frame,
        args: [Arg; 3],
    },
    Rotate {
        abs: bool,
        frame: Frame,
        pivot: Pivot,
        args: [Expr; 3],
    },
    Scale([Arg; 3]),
    /// `mirror(xFlip, yFlip, zFlip)`: the geometry mirrored inside its scope, which stays.
    Mirror([Expr; 3]),
    /// `mirrorScope(xFlip, yFlip, zFlip)`: the scope turned over along the flagged axes; the
    /// geometry stays.
    MirrorScope([Expr; 3]),
    /// `setPivot(xyz|yzx|zxy, corner)`: the pivot and scope moved to a corner of the scope,
    /// `map` naming the old axis each new one follows there (see `ops::set_pivot`).
    SetPivot {
        map: [usize; 3],
        corner: Expr,
    },
    /// `taper(h)`: a pyramid of height h over the first polygon.
    Taper(Expr),
    /// `envelope(direction, maxHeight, base, angle, ...)`: the zoning envelope over a polygon;
    /// `sides` are the (base height, angle) pairs of front, back, right and left, or a single
    /// pair of arrays with one value per edge.
    Envelope {
        max_height: Expr,
        sides: Vec<(Expr, Expr)>,
    },
    /// `resetGeometry()`: the initial shape's geometry and scope again.
    ResetGeometry,
    /// `footprint()`: the geometry projected onto the scope's y = 0 plane.
    Footprint,
    /// `convexify()`: concave faces split into convex ones.
    Convexify,
    /// `rectify(angle)`: edges within the angle of a scope axis made parallel to it.
    Rectify(Expr),
    /// `reduceGeometry(tolerance)`: that fraction of the vertices removed by edge collapses.
    ReduceGeometry(Expr),
    /// `trim()`: the geometry cut by the shape's enabled trim planes.
    Trim,
    /// `alignScopeToGeometryBBox(xz|zx|xy|yx|yz|zy)`: the two axes turned about the third to the
    /// minimum-area rectangle around the geometry, the first along its longer side.
    AlignScopeToBBox(Axis, Axis),
    /// `scatter(domain, n, uniform|gaussian[, mean, stddev]) { ... }`: n point shapes on the
    /// surface or in the volume, each running `body`.
    Scatter {
        on_surface: bool,
        count: Expr,
        /// `Some((mean, stddev))` for `gaussian`: the mean's place in the scope (`center`,
        /// `front`, ...) and the deviation (default `'0.16`).
        gaussian: Option<(ScatterMean, Option<Arg>)>,
        body: Seq,
    },
    Center([bool; 3]),
    AlignScopeToAxes,
    AlignScopeToGeometry {
        /// `zUp`: the scope's z axis along the face normal (`yUp`: its y axis).
        z_up: bool,
        face: Option<Expr>,
        edge: EdgeChoice,
    },
    RotateScope([Expr; 3]),
    Insert(Expr),
    Primitive(Primitive, Vec<Expr>),
    ColorHex(Expr),
    ColorRgb([Expr; 3]),
    Set(SetTarget, Expr),
    /// `print(value)`: its text goes to the derivation's prints.
    Print(Expr),
    /// `report(key, value)`: the pair goes to the derivation's reports.
    Report(Expr, Expr),
    /// An operation that only changes appearance or topology (textures, UVs, normals, clean-up):
    /// parsed and skipped, with one note per kind.
    Ignored(&'static str),
    /// `innerRectangle(scope|edge) { shape : A | remainder : B }` (`combine` for `=`), or the
    /// deprecated `innerRect`, which keeps only the rectangles (`parts` is `None`).
    InnerRect {
        edge: bool,
        parts: Option<Vec<InnerPart>>,
    },
    /// `union|subtract|intersect { operationsA | operationsB }`: each operand derived from the
    /// current shape at once, its shapes unified, then the Boolean operation.
    Boolean {
        op: BoolOp,
        a: Seq,
        b: Seq,
    },
    /// `inline(append|recompose|unify) { operations }` (or one rule call or subdivision): the
    /// operations derived from the current shape at once, and the geometry of all their leaf
    /// shapes in the current shape.
    Inline {
        merge: InlineMerge,
        body: Seq,
    },
    /// `setMaterial(material)`: the shape's material attributes from a table of (name, value).
    SetMaterial(Expr),
    /// `resetMaterial(shape|geometry|all)`: the shape's material, the materials the geometry's
    /// faces carry, or both, back to the default.
    ResetMaterial(MaterialTarget),
    /// `tag(name, components)`: the components get tag `name`.
    Tag {
        name: Expr,
        target: TagTarget,
    },
    /// `deleteTags(query, components)`: the tags `query` matches (all without one) are deleted.
    DeleteTags {
        query: Option<Expr>,
        target: TagTarget,
    },
    /// A CGA operation this engine does not implement: the file loads (its parts' successors are
    /// resolved like any others), and a derivation that reaches it stops with `message` here.
    Unsupported {
        message: String,
        parts: Vec<Seq>,
    },
}

/// How `inline` combines its leaf shapes' geometry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InlineMerge {
    /// As they are, each leaf a piece of its own (the default).
    Append,
    /// Reconnected where they share vertices and edges: one piece.
    Recompose,
    /// Merged by Boolean union.
    Unify,
}

/// The type an `edgeAttr.get*` function reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElemKind {
    Float,
    String,
    Bool,
}

/// Which material `resetMaterial` resets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaterialTarget {
    Shape,
    Geometry,
    All,
}

/// The components `tag` and `deleteTags` work on: `auto` is the geometry's highest-dimensional
/// ones (faces, or the edges of an edge shape, the vertex of a point shape).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TagTarget {
    Auto,
    All,
    Faces,
    Edges,
    Vertices,
}

/// Reference from a successor to the rule it invokes; filled in by the checker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    Unresolved,
    /// No rule of that name: the successor is a terminal.
    Terminal,
    Rule(usize),
}

#[derive(Clone, Debug, PartialEq)]
pub enum ItemKind {
    /// Boxed: the largest operation is several times the size of the other kinds.
    Op(Box<Op>),
    Successor {
        name: String,
        args: Vec<Expr>,
        target: Target,
    },
    Push(Seq),
    /// A choice (`case c : A else : B`, `p% : ...`) as the whole of a `[ ... ]`: the branch
    /// taken runs in its place.
    Choice(Box<Body>),
    Nil,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    pub kind: ItemKind,
    pub span: Span,
}

pub type Seq = Vec<Item>;

#[derive(Clone, Debug, PartialEq)]
pub enum Body {
    Seq(Seq),
    /// `p% : A  q% : B  else : C`; probabilities are percentages. Branches may nest choices.
    Stochastic {
        branches: Vec<(Expr, Body)>,
        otherwise: Box<Body>,
    },
    /// `case c : A  case d : B  else : C`.
    Cases {
        branches: Vec<(Expr, Body)>,
        otherwise: Box<Body>,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    pub name: String,
    pub params: Vec<String>,
    /// `Name(params) with (x := ...) --> ...`: locals evaluated when the rule runs, read as
    /// parameters after `params`.
    pub locals: Vec<(String, Expr)>,
    pub body: Body,
    /// The rule's name in the source (diagnostics point here).
    pub span: Span,
    /// The [`Unit`] (rule file) whose names the rule sees.
    pub unit: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub enum RangeSpec {
    Numeric(f64, f64),
    Values(Vec<Lit>),
}

/// The user-interface annotations CityEngine shows in its inspector, kept for parameter lists.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UiInfo {
    pub hidden: bool,
    pub group: Option<String>,
    pub order: Option<f64>,
    pub description: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct AttrDecl {
    pub name: String,
    pub value: Expr,
    pub range: Option<(RangeSpec, Span)>,
    pub is_const: bool,
    pub ui: UiInfo,
    pub span: Span,
    /// The [`Unit`] (rule file) whose names the value sees.
    pub unit: usize,
}

/// A user function `name(params) = expr` (or `name = expr`), evaluated at each call.
#[derive(Clone, Debug, PartialEq)]
pub struct FuncDecl {
    pub name: String,
    pub params: Vec<String>,
    pub body: Expr,
    pub span: Span,
    /// The [`Unit`] (rule file) whose names the body sees.
    pub unit: usize,
}

/// `import prefix : "file.cga"`; the prefix is `None` for `import "file.cga"`.
#[derive(Clone, Debug, PartialEq)]
pub struct Import {
    pub prefix: Option<String>,
    pub path: String,
    /// `None` without parentheses: every attribute the importing file also declares propagates.
    /// `(a, b = expr)`: `a` is protected (keeps its own value), `b` takes `expr`, evaluated in
    /// the importing file; `()` protects them all.
    pub attrs: Option<Vec<(String, Option<Expr>)>>,
    pub span: Span,
}

/// The names one rule file sees, by index into [`File`]'s lists: its own attributes, constants,
/// functions and rules, then those of the files it imports (as `prefix.name`, or merged without
/// a prefix). Functions and rules map a name to its overloads (parameter count, index).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Unit {
    pub decls: HashMap<String, (usize, bool)>,
    pub funcs: HashMap<String, Vec<(usize, usize)>>,
    pub rules: HashMap<String, Vec<(usize, usize)>>,
    /// Import prefix → the imported file's unit.
    pub prefixes: Vec<(String, usize)>,
    /// The folder of the unit's file: its imports and `i()` assets resolve from here.
    pub dir: std::path::PathBuf,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct File {
    /// Attributes and constants in declaration order (the rule file's, then its imports').
    pub decls: Vec<AttrDecl>,
    pub funcs: Vec<FuncDecl>,
    pub imports: Vec<Import>,
    pub rules: Vec<Rule>,
    pub start_shapes: Vec<(String, Span)>,
    /// Index into `rules` of the rule marked `@StartRule`.
    pub start_rule: Option<usize>,
    /// Things CityEngine accepts that this engine skips or approximates, one per kind.
    pub notes: Vec<Diag>,
    /// Unit 0 is the rule file, the others the files it imports (see `imports.rs`).
    pub units: Vec<Unit>,
    /// The rule file's styles other than Default (`style Name`), in declaration order.
    pub styles: Vec<String>,
    /// Whether a file reads component tags (`isTagged`, `geometry.tags`, `geometry.hasTags`):
    /// only then are tags kept (nothing else can see them).
    pub reads_tags: bool,
}
