//! URDF → MJCF, keeping the dynamics exactly as the URDF writes them.
//!
//! MuJoCo's own URDF importer fuses fixed-joint links away (and with them the base, since a
//! URDF root has no joint), rejects welded links whose inertia alone breaks the triangle
//! inequality, and rejects massless moving links. This converter instead:
//! - adds a free joint at the root (a massless `world`-like root with a single floating or
//!   fixed child hands the base on to that child);
//! - keeps every fixed-joint link as a massless body (a frame: feet are found by link name)
//!   and merges its inertia into the moving body it is welded to, exactly (parallel axes);
//! - folds a massless moving link into its single moving child as an extra joint of that
//!   child's body, placed and oriented so that the kinematics are unchanged;
//! - ignores visuals (their meshes need not exist); collision primitives are kept, collision
//!   meshes are skipped with a warning (the IMF needs no geometry).

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// Masses at or below this count as zero (MuJoCo's `mjMINVAL`).
const MIN_MASS: f64 = 1e-15;

#[derive(Debug, Clone)]
struct Inertial {
    /// Pose of the inertial frame (COM, principal or not) in the link frame.
    origin: Isometry3<f64>,
    mass: f64,
    inertia: Matrix3<f64>,
}

#[derive(Debug, Clone)]
enum Geometry {
    Box(Vector3<f64>),
    Cylinder { radius: f64, length: f64 },
    Sphere(f64),
    Mesh(String),
}

#[derive(Debug, Clone)]
struct Link {
    name: String,
    inertial: Option<Inertial>,
    collisions: Vec<(Isometry3<f64>, Geometry)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum JointKind {
    Fixed,
    Revolute,
    Continuous,
    Prismatic,
    Floating,
}

#[derive(Debug, Clone)]
struct Joint {
    name: String,
    kind: JointKind,
    parent: usize,
    child: usize,
    origin: Isometry3<f64>,
    axis: Vector3<f64>,
    limit: Option<(f64, f64)>,
    damping: f64,
    friction: f64,
}

/// What is wrong with a URDF; each message names the element (as the converter's messages
/// always have).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrdfError {
    #[error("not well-formed XML: {0}")]
    Xml(String),
    #[error("<{element}> needs the attribute '{key}'")]
    MissingAttribute { element: String, key: String },
    /// An attribute that is not the number(s) it must be (`expected`: "a finite number", …).
    #[error("<{element}> attribute {key}=\"{value}\" is not {expected}")]
    BadAttribute { element: String, key: String, value: String, expected: &'static str },
    /// Inside one link or joint (`kind`: "link" or "joint").
    #[error("{kind} '{name}': {cause}")]
    In { kind: &'static str, name: String, cause: Box<UrdfError> },
    /// A link or joint element that is incomplete or unsupported.
    #[error("{0}")]
    Element(String),
    /// The document and its kinematic tree: a root element other than `<robot>`, no link or a
    /// link defined twice, no root link or several, loops, unconnected links, a floating joint
    /// below the root, massless bodies MuJoCo cannot simulate.
    #[error("{0}")]
    Tree(String),
}

/// A URDF turned into MJCF text, with what was left out.
#[derive(Debug, Clone)]
pub struct Converted {
    pub mjcf: String,
    pub warnings: Vec<String>,
    /// Names of the movable joints, in tree order.
    pub joints: Vec<String>,
}

/// Converts the URDF at `path` (its text is `text`) to MJCF; errors name the element.
pub fn urdf_to_mjcf(path: &Path, text: &str) -> Result<Converted, UrdfError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| UrdfError::Xml(e.to_string()))?;
    let robot = doc.root_element();
    if robot.tag_name().name() != "robot" {
        return Err(UrdfError::Tree(format!(
            "root element is <{}>, expected <robot>",
            robot.tag_name().name()
        )));
    }
    let mut warnings = Vec::new();
    let mut links = Vec::new();
    let mut index = HashMap::new();
    for l in robot.children().filter(|n| n.has_tag_name("link")) {
        let link = parse_link(l, &mut warnings)?;
        if index.insert(link.name.clone(), links.len()).is_some() {
            return Err(UrdfError::Tree(format!("link '{}' is defined twice", link.name)));
        }
        links.push(link);
    }
    if links.is_empty() {
        return Err(UrdfError::Tree("the URDF has no <link>".into()));
    }
    let mut joints = Vec::new();
    for j in robot.children().filter(|n| n.has_tag_name("joint")) {
        joints.push(parse_joint(j, &index, &mut warnings)?);
    }
    let tree = Tree::new(links, joints)?;
    let name = robot.attribute("name").unwrap_or("robot");
    let mut c = Emitter { tree: &tree, out: String::new(), warnings, joint_names: Vec::new() };
    c.emit_model(name, path)?;
    Ok(Converted { mjcf: c.out, warnings: c.warnings, joints: c.joint_names })
}

fn bad_attribute(n: roxmltree::Node, key: &str, value: &str, expected: &'static str) -> UrdfError {
    UrdfError::BadAttribute {
        element: n.tag_name().name().into(),
        key: key.into(),
        value: value.into(),
        expected,
    }
}

fn attr_f64(n: roxmltree::Node, key: &str, default: Option<f64>) -> Result<f64, UrdfError> {
    match n.attribute(key) {
        None => default.ok_or_else(|| UrdfError::MissingAttribute {
            element: n.tag_name().name().into(),
            key: key.into(),
        }),
        Some(s) => s
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| bad_attribute(n, key, s, "a finite number")),
    }
}

fn vec3(n: roxmltree::Node, key: &str, default: [f64; 3]) -> Result<Vector3<f64>, UrdfError> {
    let Some(s) = n.attribute(key) else { return Ok(Vector3::from(default)) };
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|t| t.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad_attribute(n, key, s, "three numbers"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(bad_attribute(n, key, s, "three finite numbers")),
    }
}

/// `<origin xyz rpy>`; URDF's rpy is R = Rz(yaw) Ry(pitch) Rx(roll).
fn origin(parent: roxmltree::Node) -> Result<Isometry3<f64>, UrdfError> {
    let Some(o) = parent.children().find(|n| n.has_tag_name("origin")) else {
        return Ok(Isometry3::identity());
    };
    let xyz = vec3(o, "xyz", [0.0; 3])?;
    let rpy = vec3(o, "rpy", [0.0; 3])?;
    Ok(Isometry3::from_parts(Translation3::from(xyz), UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z)))
}

fn child<'a>(n: roxmltree::Node<'a, 'a>, tag: &str) -> Option<roxmltree::Node<'a, 'a>> {
    n.children().find(|c| c.has_tag_name(tag))
}

/// `e` as an error inside the link or joint `name`.
fn within<'a>(kind: &'static str, name: &'a str) -> impl Fn(UrdfError) -> UrdfError + 'a {
    move |e| UrdfError::In { kind, name: name.to_string(), cause: Box::new(e) }
}

fn parse_link(l: roxmltree::Node, warnings: &mut Vec<String>) -> Result<Link, UrdfError> {
    let name =
        l.attribute("name").ok_or_else(|| UrdfError::Element("a <link> has no name".into()))?.to_string();
    let ctx = within("link", &name);
    let inertial = match child(l, "inertial") {
        None => None,
        Some(i) => {
            let mass =
                child(i, "mass").ok_or_else(|| ctx(UrdfError::Element("<inertial> has no <mass>".into())))?;
            let mass = attr_f64(mass, "value", None).map_err(&ctx)?;
            if mass < 0.0 {
                return Err(ctx(UrdfError::Element(format!("negative mass {mass}"))));
            }
            let inertia = match child(i, "inertia") {
                None => Matrix3::zeros(),
                Some(t) => {
                    let g = |k| attr_f64(t, k, Some(0.0)).map_err(&ctx);
                    let (xx, yy, zz, xy, xz, yz) =
                        (g("ixx")?, g("iyy")?, g("izz")?, g("ixy")?, g("ixz")?, g("iyz")?);
                    Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
                }
            };
            Some(Inertial { origin: origin(i).map_err(&ctx)?, mass, inertia })
        }
    };
    let mut collisions = Vec::new();
    for c in l.children().filter(|n| n.has_tag_name("collision")) {
        let Some(g) = child(c, "geometry").and_then(|g| g.children().find(|n| n.is_element())) else {
            continue;
        };
        let geom = match g.tag_name().name() {
            "box" => Geometry::Box(vec3(g, "size", [0.0; 3]).map_err(&ctx)?),
            "cylinder" => Geometry::Cylinder {
                radius: attr_f64(g, "radius", None).map_err(&ctx)?,
                length: attr_f64(g, "length", None).map_err(&ctx)?,
            },
            "sphere" => Geometry::Sphere(attr_f64(g, "radius", None).map_err(&ctx)?),
            "mesh" => Geometry::Mesh(g.attribute("filename").unwrap_or("").to_string()),
            other => {
                warnings.push(format!("link '{name}': collision <{other}> is not supported; skipped"));
                continue;
            }
        };
        collisions.push((origin(c).map_err(&ctx)?, geom));
    }
    Ok(Link { name: name.clone(), inertial, collisions })
}

fn parse_joint(
    j: roxmltree::Node,
    index: &HashMap<String, usize>,
    warnings: &mut Vec<String>,
) -> Result<Joint, UrdfError> {
    let name =
        j.attribute("name").ok_or_else(|| UrdfError::Element("a <joint> has no name".into()))?.to_string();
    let ctx = within("joint", &name);
    let kind = match j.attribute("type").unwrap_or("") {
        "fixed" => JointKind::Fixed,
        "revolute" => JointKind::Revolute,
        "continuous" => JointKind::Continuous,
        "prismatic" => JointKind::Prismatic,
        "floating" => JointKind::Floating,
        other => {
            return Err(ctx(UrdfError::Element(format!(
                "type \"{other}\" is not supported (fixed, revolute, continuous, prismatic, floating)"
            ))));
        }
    };
    let link_of = |tag: &str| -> Result<usize, UrdfError> {
        let l = child(j, tag)
            .and_then(|n| n.attribute("link"))
            .ok_or_else(|| ctx(UrdfError::Element(format!("no <{tag} link=...>"))))?;
        index
            .get(l)
            .copied()
            .ok_or_else(|| ctx(UrdfError::Element(format!("<{tag}> names unknown link '{l}'"))))
    };
    let axis = match child(j, "axis") {
        None => Vector3::x(),
        Some(a) => vec3(a, "xyz", [1.0, 0.0, 0.0]).map_err(&ctx)?,
    };
    if axis.norm() < 1e-12
        && matches!(kind, JointKind::Revolute | JointKind::Continuous | JointKind::Prismatic)
    {
        return Err(ctx(UrdfError::Element("<axis> is zero".into())));
    }
    let limit = match (kind, child(j, "limit")) {
        (JointKind::Revolute | JointKind::Prismatic, Some(l)) => Some((
            attr_f64(l, "lower", Some(0.0)).map_err(&ctx)?,
            attr_f64(l, "upper", Some(0.0)).map_err(&ctx)?,
        )),
        _ => None,
    }
    .filter(|(lo, hi)| lo < hi);
    let (damping, friction) = match child(j, "dynamics") {
        None => (0.0, 0.0),
        Some(d) => (
            attr_f64(d, "damping", Some(0.0)).map_err(&ctx)?,
            attr_f64(d, "friction", Some(0.0)).map_err(&ctx)?,
        ),
    };
    if child(j, "mimic").is_some() {
        warnings.push(format!("joint '{name}': <mimic> is ignored (the joint is independent)"));
    }
    Ok(Joint {
        name: name.clone(),
        kind,
        parent: link_of("parent")?,
        child: link_of("child")?,
        origin: origin(j).map_err(&ctx)?,
        axis: axis.normalize(),
        limit,
        damping,
        friction,
    })
}

/// Mass, COM and inertia about the COM, in some frame.
#[derive(Debug, Clone, Copy)]
struct MassProps {
    mass: f64,
    com: Vector3<f64>,
    inertia: Matrix3<f64>,
}

impl MassProps {
    const ZERO: Self = Self {
        mass: 0.0,
        com: Vector3::new(0.0, 0.0, 0.0),
        inertia: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// The sum of two rigidly joined parts (parallel-axis theorem).
    fn add(self, other: Self) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Self::ZERO;
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |p: &Self| {
            let d = p.com - com;
            p.mass * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
        };
        Self { mass, com, inertia: self.inertia + other.inertia + shift(&self) + shift(&other) }
    }
}

struct Tree {
    links: Vec<Link>,
    joints: Vec<Joint>,
    /// Joint whose child is each link (None for the root).
    parent_joint: Vec<Option<usize>>,
    /// Child joints of each link, in file order.
    children: Vec<Vec<usize>>,
    root: usize,
    /// Mass properties of each moving link's weld group, in that link's frame.
    merged: Vec<MassProps>,
}

impl Tree {
    fn new(links: Vec<Link>, joints: Vec<Joint>) -> Result<Self, UrdfError> {
        let n = links.len();
        let mut parent_joint: Vec<Option<usize>> = vec![None; n];
        let mut children = vec![Vec::new(); n];
        for (k, j) in joints.iter().enumerate() {
            if let Some(other) = parent_joint[j.child] {
                return Err(UrdfError::Tree(format!(
                    "link '{}' is the child of two joints ('{}' and '{}')",
                    links[j.child].name, joints[other].name, j.name
                )));
            }
            parent_joint[j.child] = Some(k);
            children[j.parent].push(k);
        }
        let roots: Vec<usize> = (0..n).filter(|&l| parent_joint[l].is_none()).collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => return Err(UrdfError::Tree("the links form a loop: no root link".into())),
            many => {
                let names: Vec<&str> = many.iter().map(|&l| links[l].name.as_str()).collect();
                return Err(UrdfError::Tree(format!(
                    "the URDF has several root links: {}",
                    names.join(", ")
                )));
            }
        };
        let mut tree = Self { links, joints, parent_joint, children, root, merged: vec![MassProps::ZERO; n] };
        tree.check_reachable()?;
        tree.merge_welded(root, root, Isometry3::identity());
        Ok(tree)
    }

    fn check_reachable(&self) -> Result<(), UrdfError> {
        let mut seen = vec![false; self.links.len()];
        let mut stack = vec![self.root];
        while let Some(l) = stack.pop() {
            if std::mem::replace(&mut seen[l], true) {
                return Err(UrdfError::Tree(format!(
                    "link '{}' is reached twice: the joints form a loop",
                    self.links[l].name
                )));
            }
            stack.extend(self.children[l].iter().map(|&j| self.joints[j].child));
        }
        match seen.iter().position(|s| !s) {
            Some(l) => {
                Err(UrdfError::Tree(format!("link '{}' is not connected to the root", self.links[l].name)))
            }
            None => Ok(()),
        }
    }

    fn is_moving(&self, link: usize) -> bool {
        match self.parent_joint[link] {
            None => true,
            Some(j) => self.joints[j].kind != JointKind::Fixed,
        }
    }

    /// Adds `link`'s inertia, seen from `owner` (the moving link it is welded to) through
    /// `pose` (link frame in owner frame), to the owner's weld group; recurses.
    fn merge_welded(&mut self, link: usize, owner: usize, pose: Isometry3<f64>) {
        if let Some(i) = &self.links[link].inertial {
            let frame = pose * i.origin;
            let r = frame.rotation.to_rotation_matrix();
            let part = MassProps {
                mass: i.mass,
                com: frame.translation.vector,
                inertia: r * i.inertia * r.transpose(),
            };
            self.merged[owner] = self.merged[owner].add(part);
        }
        for k in self.children[link].clone() {
            let j = &self.joints[k];
            let (c, origin) = (j.child, j.origin);
            if j.kind == JointKind::Fixed {
                self.merge_welded(c, owner, pose * origin);
            } else {
                self.merge_welded(c, c, Isometry3::identity());
            }
        }
    }
}

struct Emitter<'a> {
    tree: &'a Tree,
    out: String,
    warnings: Vec<String>,
    joint_names: Vec<String>,
}

/// A joint carried down into a descendant's body: the joint and its frame in that body.
type Carried = (usize, Isometry3<f64>);

fn fmt_v(v: &Vector3<f64>) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

fn fmt_pose(p: &Isometry3<f64>) -> String {
    let q = p.rotation;
    format!("pos=\"{}\" quat=\"{} {} {} {}\"", fmt_v(&p.translation.vector), q.w, q.i, q.j, q.k)
}

impl Emitter<'_> {
    fn emit_model(&mut self, name: &str, path: &Path) -> Result<(), UrdfError> {
        let t = self.tree;
        let _ = writeln!(self.out, "<mujoco model=\"{}\">", xml_escape(name));
        let _ = writeln!(
            self.out,
            "  <!-- converted by imfloco from {} -->",
            xml_escape(&path.display().to_string())
        );
        self.out.push_str("  <compiler angle=\"radian\" inertiafromgeom=\"false\" autolimits=\"true\"/>\n");
        self.out.push_str("  <worldbody>\n");
        // A massless root (`world`) with one floating or fixed child hands the base on to it.
        let mut base = t.root;
        let mut base_pose = Isometry3::identity();
        if t.merged[t.root].mass <= MIN_MASS && t.children[t.root].len() == 1 {
            let j = &t.joints[t.children[t.root][0]];
            if j.kind == JointKind::Floating {
                base = j.child;
                base_pose = j.origin;
            }
        }
        if t.merged[base].mass <= MIN_MASS {
            return Err(UrdfError::Tree(format!(
                "the root link '{}' and the links welded to it have no mass: the floating base needs one",
                t.links[base].name
            )));
        }
        self.emit_body(base, base_pose, Vec::new(), 2, true)?;
        self.out.push_str("  </worldbody>\n</mujoco>\n");
        Ok(())
    }

    fn emit_body(
        &mut self,
        link: usize,
        pose: Isometry3<f64>,
        mut carried: Vec<Carried>,
        depth: usize,
        is_base: bool,
    ) -> Result<(), UrdfError> {
        let t = self.tree;
        let own = t.parent_joint[link].filter(|_| !is_base && t.is_moving(link));
        if let Some(j) = own {
            carried.push((j, Isometry3::identity()));
        }
        let name = &t.links[link].name;
        if t.is_moving(link) && !is_base && t.merged[link].mass <= MIN_MASS {
            return self.fold_massless(link, pose, carried, depth);
        }
        let pad = "  ".repeat(depth);
        let _ = writeln!(self.out, "{pad}<body name=\"{}\" {}>", xml_escape(name), fmt_pose(&pose));
        if is_base {
            let _ = writeln!(self.out, "{pad}  <freejoint name=\"floating_base\"/>");
        }
        for (j, frame) in &carried {
            self.emit_joint(*j, frame, depth + 1);
        }
        if t.is_moving(link) {
            let m = t.merged[link];
            let i = m.inertia;
            let _ = writeln!(
                self.out,
                "{pad}  <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{} {} {} {} {} {}\"/>",
                fmt_v(&m.com),
                m.mass,
                i[(0, 0)],
                i[(1, 1)],
                i[(2, 2)],
                i[(0, 1)],
                i[(0, 2)],
                i[(1, 2)]
            );
        }
        self.emit_collisions(link, depth + 1);
        for &k in &t.children[link] {
            let j = &t.joints[k];
            if j.kind == JointKind::Floating {
                return Err(UrdfError::Tree(format!(
                    "joint '{}': a floating joint is only supported at the root",
                    j.name
                )));
            }
            self.emit_body(j.child, j.origin, Vec::new(), depth + 1, false)?;
        }
        let _ = writeln!(self.out, "{pad}</body>");
        Ok(())
    }

    /// A massless moving link cannot be a MuJoCo body; its joint(s) go on into its single
    /// moving child, expressed in that child's frame, which leaves the kinematics unchanged.
    fn fold_massless(
        &mut self,
        link: usize,
        pose: Isometry3<f64>,
        carried: Vec<Carried>,
        depth: usize,
    ) -> Result<(), UrdfError> {
        let t = self.tree;
        let name = &t.links[link].name;
        let kids = &t.children[link];
        let [k] = kids.as_slice() else {
            return Err(UrdfError::Tree(format!(
                "link '{name}' moves but has no mass, and has {} child links: MuJoCo cannot simulate a massless moving body unless it can be folded into a single moving child",
                kids.len()
            )));
        };
        let j = &t.joints[*k];
        if j.kind == JointKind::Fixed || j.kind == JointKind::Floating {
            return Err(UrdfError::Tree(format!(
                "link '{name}' moves but has no mass, and its child '{}' is welded to it",
                t.links[j.child].name
            )));
        }
        if !t.links[link].collisions.is_empty() {
            self.warnings.push(format!(
                "link '{name}': massless moving link folded into '{}'; its collision geometry is skipped",
                t.links[j.child].name
            ));
        }
        let to_child = j.origin.inverse();
        let carried = carried.into_iter().map(|(jj, f)| (jj, to_child * f)).collect();
        self.emit_body(j.child, pose * j.origin, carried, depth, false)
    }

    fn emit_joint(&mut self, j: usize, frame: &Isometry3<f64>, depth: usize) {
        let joint = &self.tree.joints[j];
        let pad = "  ".repeat(depth);
        let kind = if joint.kind == JointKind::Prismatic { "slide" } else { "hinge" };
        let anchor = frame * Point3::origin();
        let axis = frame.rotation * joint.axis;
        let mut s = format!(
            "{pad}<joint name=\"{}\" type=\"{kind}\" pos=\"{}\" axis=\"{}\"",
            xml_escape(&joint.name),
            fmt_v(&anchor.coords),
            fmt_v(&axis)
        );
        if let Some((lo, hi)) = joint.limit {
            let _ = write!(s, " range=\"{lo} {hi}\"");
        }
        if joint.damping > 0.0 {
            let _ = write!(s, " damping=\"{}\"", joint.damping);
        }
        if joint.friction > 0.0 {
            let _ = write!(s, " frictionloss=\"{}\"", joint.friction);
        }
        s.push_str("/>\n");
        self.out.push_str(&s);
        self.joint_names.push(joint.name.clone());
    }

    fn emit_collisions(&mut self, link: usize, depth: usize) {
        let l = &self.tree.links[link];
        let pad = "  ".repeat(depth);
        for (o, g) in &l.collisions {
            let shape = match g {
                Geometry::Box(s) => format!("type=\"box\" size=\"{}\"", fmt_v(&(s / 2.0))),
                Geometry::Cylinder { radius, length } => {
                    format!("type=\"cylinder\" size=\"{radius} {}\"", length / 2.0)
                }
                Geometry::Sphere(r) => format!("type=\"sphere\" size=\"{r}\""),
                Geometry::Mesh(f) => {
                    self.warnings.push(format!("link '{}': collision mesh '{f}' skipped", l.name));
                    continue;
                }
            };
            let _ =
                writeln!(self.out, "{pad}<geom {shape} {} contype=\"1\" conaffinity=\"0\"/>", fmt_pose(o));
        }
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
