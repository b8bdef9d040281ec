//! `description/lbr4_pg70.urdf` (the Foxglove 3D panel's robot model) against the kinematic model
//! in `shared_types::kinematics` and the tool/camera transforms of `config/tidyarm.toml`.
//!
//! The URDF is read with a tiny hand-written parser (only `<link name>` and `<joint>` with its
//! `parent`, `child`, `origin`, `axis` and `limit` elements; no XML dependency), its chain is
//! composed for seeded random joint vectors, and every frame the recorder publishes (`link1` ..
//! `link7`, `flange`, `tool`, `camera`) is compared with `Lbr4::joint_frames`, `fk_flange`,
//! `fk_tool` and `fk_flange · T_flange_camera` within 1e-9 m and 1e-9 rad.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use shared_types::kinematics::{
    JOINTS, JointVector, Lbr4, Q_MAX_RAD, Q_MIN_RAD, QD_MAX_RADPS, TAU_MAX_NM, THESIS_START_Q_RAD,
};

const URDF_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../description/lbr4_pg70.urdf");
const CONFIG_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tidyarm.toml");

/// URDF joint names in FRI order (A1, A2, E1, A3, A4, A5, A6); joint i moves `link{i+1}`.
const ARM_JOINTS: [&str; JOINTS] = ["a1", "a2", "e1", "a3", "a4", "a5", "a6"];
/// The child frame ids the recorder publishes.
const RECORDER_FRAMES: [&str; 11] = [
    "base", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "flange", "tool",
    "camera",
];

const TOL_M: f64 = 1e-9;
const TOL_RAD: f64 = 1e-9;

// ---------------------------------------------------------------- a tiny URDF reader

#[derive(Debug, Clone)]
struct Limit {
    lower: f64,
    upper: f64,
    velocity: f64,
    effort: f64,
}

#[derive(Debug, Clone)]
struct Joint {
    name: String,
    kind: String,
    parent: String,
    child: String,
    origin: Isometry3<f64>,
    axis: Vector3<f64>,
    limit: Option<Limit>,
}

#[derive(Debug)]
struct Urdf {
    links: Vec<String>,
    joints: Vec<Joint>,
}

/// Drops `<!-- ... -->` comments (the file's header explains things with words like `<joint>`).
fn strip_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("<!--") {
        out.push_str(&rest[..start]);
        let end = rest[start..]
            .find("-->")
            .unwrap_or_else(|| panic!("unterminated comment in {URDF_PATH}"));
        rest = &rest[start + end + 3..];
    }
    out.push_str(rest);
    out
}

/// Every start tag `<name ...>` or `<name .../>` in `text`, as the text between the name and `>`.
fn start_tags<'a>(text: &'a str, name: &str) -> Vec<&'a str> {
    let open = format!("<{name}");
    let mut tags = Vec::new();
    let mut from = 0;
    while let Some(pos) = text[from..].find(&open) {
        let begin = from + pos + open.len();
        let next = text[begin..].chars().next();
        from = begin;
        if !matches!(next, Some(c) if c.is_whitespace() || c == '>' || c == '/') {
            continue; // e.g. `<linkage` for `<link`
        }
        let end = begin
            + text[begin..]
                .find('>')
                .unwrap_or_else(|| panic!("unterminated <{name}> tag"));
        tags.push(text[begin..end].trim_end_matches('/'));
    }
    tags
}

/// The attributes of a tag body (`name="a1" type='revolute'`).
fn attributes(tag: &str) -> BTreeMap<String, String> {
    let mut attrs = BTreeMap::new();
    let mut rest = tag.trim();
    while !rest.is_empty() {
        let eq = rest
            .find('=')
            .unwrap_or_else(|| panic!("attribute without value in `{tag}`"));
        let key = rest[..eq].trim().to_string();
        let after = rest[eq + 1..].trim_start();
        let quote = after
            .chars()
            .next()
            .filter(|c| *c == '"' || *c == '\'')
            .unwrap_or_else(|| panic!("unquoted attribute `{key}` in `{tag}`"));
        let close = after[1..]
            .find(quote)
            .unwrap_or_else(|| panic!("unterminated attribute `{key}` in `{tag}`"));
        attrs.insert(key, after[1..1 + close].to_string());
        rest = after[close + 2..].trim_start();
    }
    attrs
}

fn numbers(text: &str, what: &str) -> Vec<f64> {
    text.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .unwrap_or_else(|e| panic!("{what}: `{t}` is not a number ({e})"))
        })
        .collect()
}

fn vec3(text: &str, what: &str) -> Vector3<f64> {
    let v = numbers(text, what);
    assert_eq!(v.len(), 3, "{what}: want 3 numbers, got `{text}`");
    Vector3::new(v[0], v[1], v[2])
}

/// The attributes of the single `<name .../>` element inside a joint, if any.
fn sub_element(body: &str, joint: &str, name: &str) -> Option<BTreeMap<String, String>> {
    let tags = start_tags(body, name);
    assert!(
        tags.len() <= 1,
        "joint {joint}: {} <{name}> elements",
        tags.len()
    );
    tags.first().map(|t| attributes(t))
}

fn required(attrs: &BTreeMap<String, String>, key: &str, what: &str) -> String {
    attrs
        .get(key)
        .unwrap_or_else(|| panic!("{what}: no `{key}` attribute"))
        .clone()
}

fn parse_urdf(text: &str) -> Urdf {
    let text = strip_comments(text);
    let links = start_tags(&text, "link")
        .iter()
        .map(|t| required(&attributes(t), "name", "<link>"))
        .collect();

    let mut joints = Vec::new();
    let mut from = 0;
    while let Some(pos) = text[from..].find("<joint") {
        let start = from + pos;
        let end = start
            + text[start..]
                .find("</joint>")
                .unwrap_or_else(|| panic!("<joint> without </joint> at byte {start}"));
        let block = &text[start..end];
        from = end + "</joint>".len();

        let head_end = block.find('>').expect("joint start tag");
        let head = attributes(block["<joint".len()..head_end].trim_end_matches('/'));
        let name = required(&head, "name", "<joint>");
        let kind = required(&head, "type", &format!("joint {name}"));
        let body = &block[head_end + 1..];

        let link_of = |element: &str| {
            let attrs = sub_element(body, &name, element)
                .unwrap_or_else(|| panic!("joint {name}: no <{element}>"));
            required(&attrs, "link", &format!("joint {name} <{element}>"))
        };
        let parent = link_of("parent");
        let child = link_of("child");

        // URDF defaults: origin identity, axis (1, 0, 0).
        let origin = match sub_element(body, &name, "origin") {
            None => Isometry3::identity(),
            Some(a) => {
                let what = format!("joint {name} origin");
                let xyz = a.get("xyz").map_or(Vector3::zeros(), |s| vec3(s, &what));
                let rpy = a.get("rpy").map_or(Vector3::zeros(), |s| vec3(s, &what));
                // URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll), as nalgebra's from_euler_angles.
                Isometry3::from_parts(
                    Translation3::from(xyz),
                    UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z),
                )
            }
        };
        let axis = sub_element(body, &name, "axis").map_or(Vector3::x(), |a| {
            vec3(
                &required(&a, "xyz", &format!("joint {name} <axis>")),
                &format!("joint {name} axis"),
            )
        });
        let limit = sub_element(body, &name, "limit").map(|a| {
            let num = |key: &str| {
                let what = format!("joint {name} limit {key}");
                let v = numbers(&required(&a, key, &what), &what);
                assert_eq!(v.len(), 1, "{what}: want one number");
                v[0]
            };
            Limit {
                lower: num("lower"),
                upper: num("upper"),
                velocity: num("velocity"),
                effort: num("effort"),
            }
        });
        joints.push(Joint {
            name,
            kind,
            parent,
            child,
            origin,
            axis,
            limit,
        });
    }
    Urdf { links, joints }
}

fn load_urdf() -> Urdf {
    let text = std::fs::read_to_string(URDF_PATH)
        .unwrap_or_else(|e| panic!("cannot read {URDF_PATH}: {e}"));
    parse_urdf(&text)
}

impl Urdf {
    fn joint(&self, name: &str) -> &Joint {
        self.joints
            .iter()
            .find(|j| j.name == name)
            .unwrap_or_else(|| panic!("the URDF has no joint `{name}`"))
    }

    /// Pose of every link in the root (`base`) frame for the arm joint vector `q`
    /// (`q[i]` drives `ARM_JOINTS[i]`; other movable joints would stay at 0).
    fn link_poses(&self, q: &JointVector) -> BTreeMap<String, Isometry3<f64>> {
        let by_child: BTreeMap<&str, &Joint> =
            self.joints.iter().map(|j| (j.child.as_str(), j)).collect();
        let mut poses = BTreeMap::new();
        for link in &self.links {
            // Walk up to the root, then compose downwards.
            let mut chain = Vec::new();
            let mut at = link.as_str();
            while let Some(j) = by_child.get(at) {
                chain.push(*j);
                at = j.parent.as_str();
                assert!(
                    chain.len() <= self.joints.len(),
                    "cycle through link {link}"
                );
            }
            let mut pose = Isometry3::identity();
            for j in chain.iter().rev() {
                pose *= j.origin * self.motion(j, q);
            }
            poses.insert(link.clone(), pose);
        }
        poses
    }

    fn motion(&self, j: &Joint, q: &JointVector) -> Isometry3<f64> {
        let value = ARM_JOINTS
            .iter()
            .position(|n| *n == j.name)
            .map_or(0.0, |i| q[i]);
        match j.kind.as_str() {
            "fixed" => Isometry3::identity(),
            "revolute" | "continuous" => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Unit::new_normalize(j.axis), value),
            ),
            "prismatic" => Isometry3::from_parts(
                Translation3::from(j.axis.normalize() * value),
                UnitQuaternion::identity(),
            ),
            other => panic!("joint {}: unsupported type `{other}`", j.name),
        }
    }
}

// ---------------------------------------------------------------- the config's transforms

fn config() -> toml::Table {
    let text = std::fs::read_to_string(CONFIG_PATH)
        .unwrap_or_else(|e| panic!("cannot read {CONFIG_PATH}: {e}"));
    toml::from_str(&text).unwrap_or_else(|e| panic!("{CONFIG_PATH}: {e}"))
}

fn config_value<'a>(cfg: &'a toml::Table, path: &str) -> &'a toml::Value {
    let mut parts = path.split('.');
    let first = parts.next().unwrap();
    let mut v = cfg
        .get(first)
        .unwrap_or_else(|| panic!("{CONFIG_PATH}: no `{path}`"));
    for p in parts {
        v = v
            .get(p)
            .unwrap_or_else(|| panic!("{CONFIG_PATH}: no `{path}`"));
    }
    v
}

fn config_f64(cfg: &toml::Table, path: &str) -> f64 {
    let v = config_value(cfg, path);
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .unwrap_or_else(|| panic!("{CONFIG_PATH}: `{path}` is not a number"))
}

fn config_vec3(cfg: &toml::Table, path: &str) -> Vector3<f64> {
    let arr = config_value(cfg, path)
        .as_array()
        .unwrap_or_else(|| panic!("{CONFIG_PATH}: `{path}` is not an array"));
    assert_eq!(arr.len(), 3, "{CONFIG_PATH}: `{path}` needs 3 numbers");
    let n = |i: usize| {
        arr[i]
            .as_float()
            .or_else(|| arr[i].as_integer().map(|x| x as f64))
            .unwrap_or_else(|| panic!("{CONFIG_PATH}: `{path}`[{i}] is not a number"))
    };
    Vector3::new(n(0), n(1), n(2))
}

/// A `{ xyz_m, rpy_rad }` pose, turned into an isometry exactly as rt-config's `Pose::isometry`.
fn config_pose(cfg: &toml::Table, path: &str) -> Isometry3<f64> {
    let xyz = config_vec3(cfg, &format!("{path}.xyz_m"));
    let rpy = config_vec3(cfg, &format!("{path}.rpy_rad"));
    Isometry3::from_parts(
        Translation3::from(xyz),
        UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z),
    )
}

// ---------------------------------------------------------------- helpers

/// Position error (m) and rotation angle error (rad); 2·asin(|imag|) stays accurate near zero,
/// unlike 2·acos(w).
fn pose_error(got: &Isometry3<f64>, want: &Isometry3<f64>) -> (f64, f64) {
    let dp = (got.translation.vector - want.translation.vector).norm();
    let rel = want.rotation.inverse() * got.rotation;
    let dr = 2.0 * rel.quaternion().imag().norm().min(1.0).asin();
    (dp, dr)
}

/// Minimal LCG (Knuth's MMIX constants), uniform in [0, 1).
struct Lcg(u64);

impl Lcg {
    fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Joint vectors from slightly beyond the limits (the chain does not care).
    fn joints(&mut self) -> JointVector {
        let mut q = [0.0; JOINTS];
        for (i, qi) in q.iter_mut().enumerate() {
            let (lo, hi) = (Q_MIN_RAD[i] - 0.1, Q_MAX_RAD[i] + 0.1);
            *qi = lo + (hi - lo) * self.next_f64();
        }
        q
    }
}

// ---------------------------------------------------------------- tests

#[test]
fn every_link_referenced_by_a_joint_exists_and_base_is_the_only_root() {
    let urdf = load_urdf();
    let links: BTreeSet<&str> = urdf.links.iter().map(String::as_str).collect();
    assert_eq!(links.len(), urdf.links.len(), "duplicate <link> names");
    let mut joint_names = BTreeSet::new();
    let mut children = BTreeSet::new();
    for j in &urdf.joints {
        assert!(joint_names.insert(&j.name), "duplicate joint {}", j.name);
        for (role, link) in [("parent", &j.parent), ("child", &j.child)] {
            assert!(
                links.contains(link.as_str()),
                "joint {}: {role} link `{link}` is not declared",
                j.name
            );
        }
        assert!(
            children.insert(j.child.as_str()),
            "link {} is the child of more than one joint",
            j.child
        );
    }
    let roots: Vec<&str> = links.difference(&children).copied().collect();
    assert_eq!(roots, ["base"], "roots of the link tree");
}

#[test]
fn frame_names_and_joint_order_are_the_recorders() {
    let urdf = load_urdf();
    for frame in RECORDER_FRAMES {
        assert!(
            urdf.links.iter().any(|l| l == frame),
            "link `{frame}` missing (the recorder publishes it as a child frame id)"
        );
    }
    for (i, name) in ARM_JOINTS.iter().enumerate() {
        let j = urdf.joint(name);
        let parent = if i == 0 {
            "base".to_string()
        } else {
            format!("link{i}")
        };
        assert_eq!(j.kind, "revolute", "joint {name}: type");
        assert_eq!(j.parent, parent, "joint {name}: parent");
        assert_eq!(j.child, format!("link{}", i + 1), "joint {name}: child");
    }
    for (child, parent) in [
        ("flange", "link7"),
        ("tool", "flange"),
        ("camera", "flange"),
    ] {
        let j = urdf
            .joints
            .iter()
            .find(|j| j.child == child)
            .unwrap_or_else(|| panic!("no joint has child link `{child}`"));
        assert_eq!(j.kind, "fixed", "link {child}: joint {} type", j.name);
        assert_eq!(j.parent, parent, "link {child}: joint {} parent", j.name);
    }
    let movable: Vec<&str> = urdf
        .joints
        .iter()
        .filter(|j| j.kind != "fixed")
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(
        movable, ARM_JOINTS,
        "movable joints (all others must be fixed)"
    );
}

#[test]
fn joint_limits_match_the_kinematic_model() {
    let urdf = load_urdf();
    for (i, name) in ARM_JOINTS.iter().enumerate() {
        let l = urdf
            .joint(name)
            .limit
            .clone()
            .unwrap_or_else(|| panic!("joint {name}: no <limit>"));
        for (what, got, want) in [
            ("lower", l.lower, Q_MIN_RAD[i]),
            ("upper", l.upper, Q_MAX_RAD[i]),
            ("velocity", l.velocity, QD_MAX_RADPS[i]),
            ("effort", l.effort, TAU_MAX_NM[i]),
        ] {
            assert!(
                (got - want).abs() <= 1e-12,
                "joint {name} (link{}): limit {what} = {got}, kinematics.rs has {want} (error {:e})",
                i + 1,
                got - want
            );
        }
    }
}

#[test]
fn frames_match_the_dh_model_at_random_joints() {
    let urdf = load_urdf();
    let cfg = config();
    let flange_tool = config_pose(&cfg, "cell.T_flange_tool");
    let flange_camera = config_pose(&cfg, "camera.T_flange_camera");
    // As every process builds it: Lbr4::new(cfg.cell.t_flange_tool.isometry()).
    let arm = Lbr4::new(flange_tool);

    let mut rng = Lcg(0x7101_da12);
    let mut cases = vec![[0.0; JOINTS], THESIS_START_Q_RAD, Q_MIN_RAD, Q_MAX_RAD];
    cases.extend((0..2000).map(|_| rng.joints()));

    let mut worst = (0.0_f64, 0.0_f64);
    for q in &cases {
        let poses = urdf.link_poses(q);
        let frames = arm.joint_frames(q);
        let flange = arm.fk_flange(q);
        let mut want: Vec<(String, Isometry3<f64>)> = (0..=JOINTS)
            .map(|k| {
                let name = if k == 0 {
                    "base".to_string()
                } else {
                    format!("link{k}")
                };
                (name, frames[k])
            })
            .collect();
        want.push(("flange".into(), flange));
        want.push(("tool".into(), arm.fk_tool(q)));
        want.push(("camera".into(), flange * flange_camera));

        for (link, want) in &want {
            let got = poses
                .get(link)
                .unwrap_or_else(|| panic!("link {link}: not in the URDF"));
            let (dp, dr) = pose_error(got, want);
            worst = (worst.0.max(dp), worst.1.max(dr));
            assert!(
                dp <= TOL_M && dr <= TOL_RAD,
                "link {link}: position error {dp:.3e} m, rotation error {dr:.3e} rad at q = {q:?}\n  \
                 URDF  {got}\n  model {want}"
            );
        }
    }
    eprintln!(
        "{} joint vectors: worst position error {:.2e} m, rotation error {:.2e} rad",
        cases.len(),
        worst.0,
        worst.1
    );
}

#[test]
fn fingers_sit_inside_the_stroke_with_their_tips_at_the_tcp() {
    // Only the joint origins are parsed; the finger frames are at the inner jaw faces, and
    // description/lbr4_pg70.urdf draws the finger_length_m long fingers from there.
    let urdf = load_urdf();
    let cfg = config();
    let tcp_z = config_pose(&cfg, "cell.T_flange_tool").translation.vector.z;
    let length = config_f64(&cfg, "gripper.finger_length_m");
    let (open_min, open_max) = (
        config_f64(&cfg, "gripper.opening_min_m"),
        config_f64(&cfg, "gripper.opening_max_m"),
    );
    let finger = |name: &str| {
        let j = urdf
            .joints
            .iter()
            .find(|j| j.child == name)
            .unwrap_or_else(|| panic!("no joint has child link `{name}`"));
        assert_eq!(j.parent, "flange", "link {name}: parent");
        j.origin.translation.vector
    };
    let (left, right) = (finger("finger_left"), finger("finger_right"));
    let opening = left.y - right.y;
    assert!(
        (open_min..=open_max).contains(&opening),
        "finger_left/finger_right: opening {opening} m outside [{open_min}, {open_max}]"
    );
    for (name, p) in [("finger_left", left), ("finger_right", right)] {
        assert!(
            (p.z + length - tcp_z).abs() < 1e-12,
            "link {name}: tip at {} m, TCP at {tcp_z} m",
            p.z + length
        );
        assert!(
            p.x.abs() < 1e-12,
            "link {name}: off the jaw axis by {} m",
            p.x
        );
    }
}
