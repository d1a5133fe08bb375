//! Where the paths a rule file names (imports, `i()` assets, file functions) resolve: a
//! CityEngine workspace and project.
//!
//! CityEngine keeps rule files in projects (`PROJECT/rules/...`, `PROJECT/assets/...`) inside a
//! workspace that also holds libraries such as `ESRI.lib`. A path is resolved as CityEngine does:
//!
//! - `/NAME/...` is a workspace path: `WORKSPACE/NAME/...`;
//! - any other path is relative to the folder of the file that names it, and where nothing is
//!   there, to the project root, its `rules` folder and its `assets` folder (so `rules/lib.cga`,
//!   `lib/facade.cga` and `assets/door.obj` work from any folder of the project).
//!
//! Nothing outside the workspace and the project is read, by `..`, an absolute path or a link.
//! A rule package (`.rpk`) unpacked to a folder is a project whose `.ws/` folder is its
//! workspace.

use std::path::{Component, Path, PathBuf};

/// The workspace and project a rule file belongs to, both canonical.
#[derive(Clone, Debug)]
pub struct Workspace {
    root: PathBuf,
    project: PathBuf,
    /// Every regular file of the project and the workspace, listed when first searched.
    listing: std::sync::Arc<std::sync::OnceLock<Vec<String>>>,
    /// The bounding boxes of the assets the asset functions measured (`None`: unreadable).
    bounds: std::sync::Arc<std::sync::Mutex<std::collections::HashMap<PathBuf, Option<[glam::DVec3; 2]>>>>,
}

/// Most files a file search lists, and how deep it looks.
const MAX_LISTED_FILES: usize = 100_000;
const MAX_LISTING_DEPTH: usize = 16;

/// Largest table or text file the file functions read.
pub const MAX_TEXT_FILE_BYTES: u64 = 16 << 20;

/// Why a path resolves to no file.
#[derive(Debug, PartialEq, Eq)]
pub enum PathError {
    /// It would leave the workspace and the project.
    Outside,
    /// Nothing is there.
    Missing,
}

/// The folder a path names, `.` for the empty path.
fn folder(p: &Path) -> &Path {
    if p.as_os_str().is_empty() {
        Path::new(".")
    } else {
        p
    }
}

/// Whether `dir` is a CityEngine project root: it has a `.project` file, or it is an unpacked
/// rule package (named `*.rpk`, or holding the package's `.ws` workspace folder).
fn is_project(dir: &Path) -> bool {
    dir.join(".project").is_file()
        || dir.join(".ws").is_dir()
        || dir.extension().is_some_and(|e| e.eq_ignore_ascii_case("rpk"))
}

/// Whether `dir` is a CityEngine workspace: it holds `ESRI.lib` or Eclipse's `.metadata`.
fn is_workspace(dir: &Path) -> bool {
    dir.join("ESRI.lib").is_dir() || dir.join(".metadata").is_dir()
}

/// Resolves `.` and `..` without touching the file system; `None` if `..` climbs above the start.
fn normalize(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    Some(out)
}

impl Workspace {
    /// The workspace a rule file sits in, found from its folders the way a CityEngine workspace
    /// is laid out: the project is the nearest folder above the file that is a project root
    /// (a `.project` file, or an unpacked `.rpk`); the workspace is the project's `.ws`, else the nearest folder above the project holding
    /// `ESRI.lib` or `.metadata`, else the folder holding a `.project` project, else the project
    /// itself. A rule file in none of these is its own folder's project and workspace.
    pub fn find(rule_file: &Path) -> Result<Workspace, PathError> {
        let dir =
            folder(rule_file.parent().unwrap_or(Path::new("."))).canonicalize().map_err(|_| PathError::Missing)?;
        let project = dir.ancestors().find(|a| is_project(a)).unwrap_or(&dir).to_path_buf();
        let root = if project.join(".ws").is_dir() {
            project.join(".ws").canonicalize().map_err(|_| PathError::Missing)?
        } else if let Some(ws) = project.ancestors().skip(1).find(|a| is_workspace(a)) {
            ws.to_path_buf()
        } else if project.join(".project").is_file() {
            project.parent().unwrap_or(&project).to_path_buf()
        } else {
            project.clone()
        };
        Ok(Workspace { root, project, listing: Default::default(), bounds: Default::default() })
    }

    /// `root` as the workspace (`--workspace`), with the rule file's project found as in
    /// [`Workspace::find`].
    pub fn at(root: &Path, rule_file: &Path) -> Result<Workspace, PathError> {
        let found = Workspace::find(rule_file)?;
        let root = folder(root).canonicalize().map_err(|_| PathError::Missing)?;
        if !root.is_dir() {
            return Err(PathError::Missing);
        }
        Ok(Workspace { root, project: found.project, listing: Default::default(), bounds: Default::default() })
    }

    /// One folder as both workspace and project: nothing outside it is read.
    pub fn folder(dir: &Path) -> Result<Workspace, PathError> {
        let dir = folder(dir).canonicalize().map_err(|_| PathError::Missing)?;
        Ok(Workspace { root: dir.clone(), project: dir, listing: Default::default(), bounds: Default::default() })
    }

    /// As [`Workspace::folder`]; a folder that does not exist is a workspace where nothing
    /// resolves.
    pub fn folder_or_nothing(dir: &Path) -> Workspace {
        Workspace::folder(dir).unwrap_or_else(|_| Workspace {
            root: dir.to_owned(),
            project: dir.to_owned(),
            listing: Default::default(),
            bounds: Default::default(),
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn project(&self) -> &Path {
        &self.project
    }

    fn allows(&self, p: &Path) -> bool {
        p.starts_with(&self.root) || p.starts_with(&self.project)
    }

    /// The folder tree (workspace or project) holding `p`: what a file read from `p` may reach.
    pub fn tree_of(&self, p: &Path) -> &Path {
        if p.starts_with(&self.project) {
            &self.project
        } else {
            &self.root
        }
    }

    /// The regular file at `candidate` (already normalized), if it lies inside after links are
    /// followed.
    fn file_at(&self, candidate: &Path) -> Result<PathBuf, PathError> {
        if !self.allows(candidate) {
            return Err(PathError::Outside);
        }
        let c = candidate.canonicalize().map_err(|_| PathError::Missing)?;
        if !self.allows(&c) {
            return Err(PathError::Outside);
        }
        if !c.is_file() {
            return Err(PathError::Missing);
        }
        Ok(c)
    }

    /// The files a CityEngine search query (`fileSearch`, `fileRandom`, the asset functions)
    /// matches, sorted: `*` and `?` wildcards, tried against each file's path relative to the
    /// project, to its `assets` folder and (with a leading `/`) to the workspace. Each is given
    /// as a path [`Workspace::resolve`] finds from the project. Regular-expression queries (`$`)
    /// match nothing.
    pub fn search(&self, query: &str) -> Vec<String> {
        let query = query.trim().trim_matches('\'');
        if query.starts_with('$') || query.is_empty() {
            return Vec::new();
        }
        let listing = self.listing.get_or_init(|| self.list_files());
        let mut found: Vec<String> = listing
            .iter()
            .filter(|p| {
                let in_project = p.strip_prefix('/').and_then(|w| self.project_relative(w));
                wildcard(query, p)
                    || in_project.as_deref().is_some_and(|r| {
                        wildcard(query, r) || r.strip_prefix("assets/").is_some_and(|a| wildcard(query, a))
                    })
            })
            .cloned()
            .collect();
        found.sort();
        found.dedup();
        found
    }

    /// A workspace path (without its `/`) relative to the project, if the project holds it.
    fn project_relative(&self, workspace_path: &str) -> Option<String> {
        let abs = self.root.join(workspace_path);
        abs.strip_prefix(&self.project).ok().map(|r| r.to_string_lossy().replace('\\', "/"))
    }

    /// Every regular file under the workspace and the project, as workspace paths (`/x/y`), or
    /// project paths where the project lies outside the workspace (an unpacked `.rpk`).
    fn list_files(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (tree, prefix) in [(&self.root, "/"), (&self.project, "")] {
            if prefix.is_empty() && self.project.starts_with(&self.root) {
                continue;
            }
            let mut stack = vec![(tree.clone(), 0usize)];
            while let Some((dir, depth)) = stack.pop() {
                let Ok(entries) = std::fs::read_dir(&dir) else { continue };
                for entry in entries.flatten() {
                    if out.len() >= MAX_LISTED_FILES {
                        return out;
                    }
                    let Ok(kind) = entry.file_type() else { continue };
                    let path = entry.path();
                    if kind.is_dir() && depth < MAX_LISTING_DEPTH {
                        stack.push((path, depth + 1));
                    } else if kind.is_file() {
                        if let Ok(rel) = path.strip_prefix(tree) {
                            out.push(format!("{prefix}{}", rel.to_string_lossy().replace('\\', "/")));
                        }
                    }
                }
            }
        }
        out
    }

    /// The text of the file `rel` names from `dir`, read as CityEngine's text functions do (at
    /// most [`MAX_TEXT_FILE_BYTES`]; UTF-8, else Latin-1).
    pub fn read_text(&self, dir: &Path, rel: &str) -> Result<String, String> {
        let path = self.resolve(dir, rel).map_err(|e| match e {
            PathError::Outside => format!("\"{rel}\" leaves the workspace and the project"),
            PathError::Missing => format!("no file \"{rel}\" in the rule file's folder, its project or its workspace"),
        })?;
        let bytes = crate::files::read_regular(&path, MAX_TEXT_FILE_BYTES).map_err(|e| e.to_string())?;
        Ok(match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => e.into_bytes().iter().map(|&b| char::from(b)).collect(),
        })
    }

    /// The model of an `.obj` or glTF asset at `path` (one this workspace resolved); a glTF's
    /// buffers may not leave the tree it lies in.
    pub fn load_asset(&self, path: &Path) -> Result<crate::model::Model, String> {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
            crate::model::obj::load_model(path, "asset").map_err(|e| e.to_string())
        } else {
            crate::model::gltf::load_within(path, self.tree_of(path)).map_err(|e| e.to_string())
        }
    }

    /// The bounding box (min, max corner) of the `.obj` or glTF asset `rel` names from `dir`, as
    /// `assetInfo` and the asset-choosing functions measure it; `None` if it cannot be read.
    pub fn asset_bounds(&self, dir: &Path, rel: &str) -> Option<[glam::DVec3; 2]> {
        let path = self.resolve(dir, rel).ok()?;
        let mut cache = self.bounds.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(hit) = cache.get(&path) {
            return *hit;
        }
        let bounds = self.load_asset(&path).ok().filter(|m| !m.faces.is_empty()).map(|m| {
            let b = m.aabb();
            [b.min.as_dvec3(), b.max.as_dvec3()]
        });
        cache.insert(path, bounds);
        bounds
    }

    /// The group names (`materials`: material names) of the asset `rel` names from `dir`, in the
    /// order of their first use, which is the order `comp(g)`/`comp(m)` index them: an `.obj`
    /// file's `g` and `usemtl` lines, a glTF file's mesh and material names. Empty if the asset
    /// cannot be read.
    pub fn asset_names(&self, dir: &Path, rel: &str, materials: bool) -> Vec<String> {
        let Some((path, bytes)) = self.asset_bytes(dir, rel) else { return Vec::new() };
        let mut names: Vec<String> = Vec::new();
        let mut add = |n: &str| {
            if !names.iter().any(|m| m == n) {
                names.push(n.to_owned());
            }
        };
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
            let keyword = if materials { "usemtl" } else { "g" };
            for line in String::from_utf8_lossy(&bytes).lines() {
                if let Some(name) = line.trim().strip_prefix(keyword).filter(|r| r.starts_with([' ', '\t'])) {
                    add(name.trim());
                }
            }
        } else if let Ok(doc) = gltf::Gltf::from_slice(&bytes) {
            if materials {
                doc.materials().enumerate().for_each(|(i, m)| add(m.name().unwrap_or(&format!("material{i}"))));
            } else {
                doc.meshes().enumerate().for_each(|(i, m)| add(m.name().unwrap_or(&format!("mesh{i}"))));
            }
        }
        names
    }

    /// The metadata value `key` of the asset `rel` names from `dir`: a glTF file's `extras` of
    /// its default scene, then of the whole asset (`.obj` files carry none).
    pub fn asset_metadata(&self, dir: &Path, rel: &str, key: &str) -> Option<serde_json::Value> {
        let (_, bytes) = self.asset_bytes(dir, rel)?;
        let doc = gltf::Gltf::from_slice(&bytes).ok()?;
        let lookup = |extras: &gltf::json::Extras| {
            let raw = extras.as_ref()?;
            let object: serde_json::Map<String, serde_json::Value> = serde_json::from_str(raw.get()).ok()?;
            object.get(key).cloned()
        };
        doc.default_scene().and_then(|s| lookup(s.extras())).or_else(|| lookup(&doc.as_json().asset.extras))
    }

    /// The path and bytes of the asset `rel` names from `dir`, read within the asset size limit.
    fn asset_bytes(&self, dir: &Path, rel: &str) -> Option<(PathBuf, Vec<u8>)> {
        let path = self.resolve(dir, rel).ok()?;
        let bytes = crate::files::read_regular(&path, crate::model::gltf::MAX_FILE_BYTES).ok()?;
        Some((path, bytes))
    }

    /// Resolves `rel`, named by a file in folder `dir`, to a regular file (canonical path).
    pub fn resolve(&self, dir: &Path, rel: &str) -> Result<PathBuf, PathError> {
        let dir = folder(dir).canonicalize().map_err(|_| PathError::Missing)?;
        if !self.allows(&dir) {
            return Err(PathError::Outside);
        }
        let rel = rel.replace('\\', "/");
        if Path::new(&rel).components().any(|c| matches!(c, Component::Prefix(_))) {
            return Err(PathError::Outside);
        }
        if let Some(workspace_path) = rel.strip_prefix('/') {
            let joined = normalize(&self.root.join(workspace_path)).ok_or(PathError::Outside)?;
            let outcome = self.file_at(&joined);
            if outcome.is_ok() {
                return outcome;
            }
            // Older CityEngine projects also named project files with a leading `/`: try the
            // folders from the naming file's up to the project before giving up.
            for above in dir.ancestors().take_while(|a| self.allows(a)) {
                if let Some(Ok(p)) = normalize(&above.join(workspace_path)).map(|c| self.file_at(&c)) {
                    return Ok(p);
                }
            }
            return outcome;
        }
        let here = normalize(&dir.join(&rel)).ok_or(PathError::Outside)?;
        match self.file_at(&here) {
            Ok(p) => Ok(p),
            Err(PathError::Outside) => Err(PathError::Outside),
            Err(PathError::Missing) => {
                // CityEngine also looks in the project, its `rules` folder (imports) and its
                // `assets` folder (assets, tables).
                for base in ["", "rules", "assets"] {
                    let candidate = normalize(&self.project.join(base).join(&rel)).ok_or(PathError::Outside)?;
                    if let Ok(p) = self.file_at(&candidate) {
                        return Ok(p);
                    }
                }
                // A project-relative `rules/...` from a copy of a project without its `.project`:
                // the `rules` folder above the naming file stands for the project's.
                if let Some(inside) = rel.strip_prefix("rules/") {
                    for above in dir.ancestors().take_while(|a| self.allows(a)) {
                        if above.file_name().is_some_and(|n| n == "rules") {
                            if let Some(Ok(p)) = normalize(&above.join(inside)).map(|c| self.file_at(&c)) {
                                return Ok(p);
                            }
                        }
                    }
                }
                Err(PathError::Missing)
            }
        }
    }
}

/// Whether `text` matches `pattern` whole, `*` standing for any run of characters and `?` for one.
fn wildcard(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    // Greedy matching with one backtrack point per `*`: linear in practice, never exponential.
    let (mut i, mut j, mut star, mut mark) = (0usize, 0usize, None, 0usize);
    while j < t.len() {
        if i < p.len() && (p[i] == '?' || p[i] == t[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some(i);
            mark = j;
            i += 1;
        } else if let Some(s) = star {
            i = s + 1;
            mark += 1;
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|c| *c == '*')
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    fn touch(p: &Path) {
        fs::create_dir_all(p.parent().expect("a parent")).expect("mkdir");
        fs::write(p, "x").expect("write");
    }

    #[test]
    fn a_project_in_a_workspace_resolves_as_cityengine_does() {
        let t = tempfile::tempdir().expect("tempdir");
        let ws = t.path().join("ws");
        touch(&ws.join("ESRI.lib/rules/Plants/Loader.cga"));
        touch(&ws.join("city/.project"));
        touch(&ws.join("city/rules/main/building.cga"));
        touch(&ws.join("city/rules/lib/facade.cga"));
        touch(&ws.join("city/assets/door.obj"));
        touch(&ws.join("city/rules/main/near.cga"));
        let w = Workspace::find(&ws.join("city/rules/main/building.cga")).expect("found");
        let ws = ws.canonicalize().expect("canonical");
        assert_eq!(w.root(), ws);
        assert_eq!(w.project(), ws.join("city"));
        let dir = ws.join("city/rules/main");
        assert_eq!(
            w.resolve(&dir, "/ESRI.lib/rules/Plants/Loader.cga"),
            Ok(ws.join("ESRI.lib/rules/Plants/Loader.cga"))
        );
        assert_eq!(w.resolve(&dir, "rules/lib/facade.cga"), Ok(ws.join("city/rules/lib/facade.cga")));
        assert_eq!(w.resolve(&dir, "assets/door.obj"), Ok(ws.join("city/assets/door.obj")));
        assert_eq!(w.resolve(&dir, "near.cga"), Ok(ws.join("city/rules/main/near.cga")));
        assert_eq!(w.resolve(&dir, "/city/assets/door.obj"), Ok(ws.join("city/assets/door.obj")));
        assert_eq!(w.resolve(&dir, "missing.cga"), Err(PathError::Missing));
        assert_eq!(w.resolve(&dir, "../../../../outside.cga"), Err(PathError::Outside));
        assert_eq!(w.resolve(&dir, "/../outside.cga"), Err(PathError::Outside));
    }

    #[test]
    fn searches_match_wildcards_against_project_assets_and_workspace_paths() {
        let t = tempfile::tempdir().expect("tempdir");
        let ws = t.path();
        touch(&ws.join("ESRI.lib/assets/Plants/Oak.obj"));
        touch(&ws.join("city/.project"));
        touch(&ws.join("city/rules/a.cga"));
        touch(&ws.join("city/assets/doors/door_1.obj"));
        touch(&ws.join("city/assets/doors/door_2.obj"));
        touch(&ws.join("city/assets/doors/door_2.jpg"));
        let w = Workspace::find(&ws.join("city/rules/a.cga")).expect("found");
        assert_eq!(
            w.search("assets/doors/door_*.obj"),
            vec!["/city/assets/doors/door_1.obj", "/city/assets/doors/door_2.obj"]
        );
        assert_eq!(w.search("doors/door_?.jpg"), vec!["/city/assets/doors/door_2.jpg"]);
        assert_eq!(w.search("/ESRI.lib/assets/Plants/*.obj"), vec!["/ESRI.lib/assets/Plants/Oak.obj"]);
        assert!(w.search("$.*").is_empty() && w.search("nothing*").is_empty());
        assert!(wildcard("a*b*c", "axxbyyc") && !wildcard("a*b", "axxbc") && wildcard("*", ""));
    }

    #[test]
    fn an_unpacked_rule_package_is_a_project_with_its_workspace_inside() {
        let t = tempfile::tempdir().expect("tempdir");
        let rpk = t.path().join("envelope.rpk");
        touch(&rpk.join("rules/typology/envelope.cga"));
        touch(&rpk.join(".ws/ESRI.lib/rules/Plants/Distributor.cga"));
        let w = Workspace::find(&rpk.join("rules/typology/envelope.cga")).expect("found");
        let rpk = rpk.canonicalize().expect("canonical");
        assert_eq!(w.project(), rpk);
        assert_eq!(w.root(), rpk.join(".ws"));
        let dir = rpk.join("rules/typology");
        assert_eq!(
            w.resolve(&dir, "/ESRI.lib/rules/Plants/Distributor.cga"),
            Ok(rpk.join(".ws/ESRI.lib/rules/Plants/Distributor.cga"))
        );
    }

    #[test]
    fn a_rule_file_outside_any_project_reads_only_its_folder() {
        let t = tempfile::tempdir().expect("tempdir");
        touch(&t.path().join("secret.cga"));
        touch(&t.path().join("mine/a.cga"));
        touch(&t.path().join("mine/sub/b.cga"));
        touch(&t.path().join("mine/rules/lib/c.cga"));
        let w = Workspace::find(&t.path().join("mine/a.cga")).expect("found");
        let mine = t.path().join("mine").canonicalize().expect("canonical");
        assert_eq!((w.root(), w.project()), (mine.as_path(), mine.as_path()));
        assert_eq!(w.resolve(&mine, "sub/b.cga"), Ok(mine.join("sub/b.cga")));
        // Without a `.project`, `rules/...` is found from the `rules` folder the file is in.
        assert_eq!(w.resolve(&mine.join("rules/lib"), "rules/lib/c.cga"), Ok(mine.join("rules/lib/c.cga")));
        assert_eq!(w.resolve(&mine.join("sub"), "/sub/b.cga"), Ok(mine.join("sub/b.cga")));
        assert_eq!(w.resolve(&mine, "../secret.cga"), Err(PathError::Outside));
        assert_eq!(w.resolve(&mine, "/../secret.cga"), Err(PathError::Outside));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(t.path().join("secret.cga"), mine.join("link.cga")).expect("symlink");
            assert_eq!(w.resolve(&mine, "link.cga"), Err(PathError::Outside));
        }
    }
}
