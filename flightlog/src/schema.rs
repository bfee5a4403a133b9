//! The `ros2msg` schema text of every type in the flight log, built the way rosbag2 builds it.
//!
//! rosbag2 stores a message type's full definition as the type's own `.msg` text followed, for
//! each type it depends on (depth first, each once, dependencies of one message in sorted order),
//! by a line of 80 `=`, a line `MSG: pkg/Type` and that type's `.msg` text. The Python
//! `mcap-ros2-support` decoder, Foxglove and Rerun's MCAP importer read exactly this form.

use std::collections::BTreeSet;

/// `.msg` texts this crate knows, by `pkg/Type` name.
const DEFINITIONS: &[(&str, &str)] = &[
    (
        "builtin_interfaces/Time",
        include_str!("../ros2/builtin_interfaces__Time.msg"),
    ),
    (
        "std_msgs/Header",
        include_str!("../ros2/std_msgs__Header.msg"),
    ),
    (
        "sensor_msgs/CompressedImage",
        include_str!("../ros2/sensor_msgs__CompressedImage.msg"),
    ),
    (
        "cbl_msgs/CblEstimate",
        include_str!("../msg/CblEstimate.msg"),
    ),
    (
        "cbl_msgs/ControlCommand",
        include_str!("../msg/ControlCommand.msg"),
    ),
    (
        "cbl_msgs/StageTiming",
        include_str!("../msg/StageTiming.msg"),
    ),
    (
        "cbl_msgs/FlightEvent",
        include_str!("../msg/FlightEvent.msg"),
    ),
    ("cbl_msgs/TruthState", include_str!("../msg/TruthState.msg")),
    (
        "geometry_msgs/Vector3",
        include_str!("../ros2/geometry_msgs__Vector3.msg"),
    ),
    (
        "geometry_msgs/Twist",
        include_str!("../ros2/geometry_msgs__Twist.msg"),
    ),
    (
        "cbl_msgs/FlownCommand",
        include_str!("../msg/FlownCommand.msg"),
    ),
    (
        "foxglove_msgs/Point2",
        include_str!("../ros2/foxglove_msgs__Point2.msg"),
    ),
    (
        "foxglove_msgs/Color",
        include_str!("../ros2/foxglove_msgs__Color.msg"),
    ),
    (
        "foxglove_msgs/CircleAnnotation",
        include_str!("../ros2/foxglove_msgs__CircleAnnotation.msg"),
    ),
    (
        "foxglove_msgs/PointsAnnotation",
        include_str!("../ros2/foxglove_msgs__PointsAnnotation.msg"),
    ),
    (
        "foxglove_msgs/TextAnnotation",
        include_str!("../ros2/foxglove_msgs__TextAnnotation.msg"),
    ),
    (
        "foxglove_msgs/ImageAnnotations",
        include_str!("../ros2/foxglove_msgs__ImageAnnotations.msg"),
    ),
];

/// The schema encoding name MCAP uses for this form.
pub const SCHEMA_ENCODING: &str = "ros2msg";

const PRIMITIVE_TYPES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// `pkg/msg/Type` or `pkg/Type` → `pkg/Type`.
fn short_name(type_name: &str) -> String {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => type_name.to_string(),
    }
}

/// The `.msg` text of a known type (`pkg/Type` or `pkg/msg/Type`).
pub fn msg_text(type_name: &str) -> Option<&'static str> {
    let name = short_name(type_name);
    DEFINITIONS
        .iter()
        .find(|(known, _)| *known == name)
        .map(|(_, text)| *text)
}

/// Field types a `.msg` text refers to that are not primitives, as `pkg/Type`.
fn dependencies(text: &str, package: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    for line in text.lines() {
        let line = line.trim_start();
        let end = line
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '/'))
            .unwrap_or(line.len());
        let (ty, rest) = line.split_at(end);
        let rest = match rest.strip_prefix('[') {
            Some(after) => after.split_once(']').map(|(_, r)| r).unwrap_or(""),
            None => rest,
        };
        if ty.is_empty() || !rest.starts_with(char::is_whitespace) {
            continue;
        }
        if PRIMITIVE_TYPES.contains(&ty) {
            continue;
        }
        if ty.contains('/') {
            found.insert(short_name(ty));
        } else {
            found.insert(format!("{package}/{ty}"));
        }
    }
    found
}

/// The full `ros2msg` definition of `type_name` with every dependency appended, as rosbag2
/// writes it; `None` if a type in the tree is unknown.
pub fn full_definition(type_name: &str) -> Option<String> {
    fn append(name: &str, seen: &mut BTreeSet<String>, out: &mut String) -> Option<()> {
        let text = msg_text(name)?;
        out.push_str(text);
        let package = name.split('/').next().unwrap_or_default();
        for dep in dependencies(text, package) {
            if seen.insert(dep.clone()) {
                out.push('\n');
                out.push_str(&"=".repeat(80));
                out.push_str("\nMSG: ");
                out.push_str(&dep);
                out.push('\n');
                append(&dep, seen, out)?;
            }
        }
        Some(())
    }
    let mut out = String::new();
    let mut seen = BTreeSet::new();
    append(&short_name(type_name), &mut seen, &mut out)?;
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compressed_image_lists_header_then_time() {
        let text = full_definition("sensor_msgs/msg/CompressedImage").unwrap();
        let header_at = text.find("MSG: std_msgs/Header\n").unwrap();
        let time_at = text.find("MSG: builtin_interfaces/Time\n").unwrap();
        assert!(header_at < time_at);
        assert!(text.starts_with(msg_text("sensor_msgs/CompressedImage").unwrap()));
        let separator = format!("\n{}\nMSG: ", "=".repeat(80));
        assert_eq!(text.matches(&separator).count(), 2);
    }

    #[test]
    fn every_dependency_appears_once() {
        for (name, _) in DEFINITIONS {
            let text = full_definition(name).unwrap();
            for (dep, _) in DEFINITIONS {
                assert!(text.matches(&format!("MSG: {dep}\n")).count() <= 1);
            }
        }
        let text = full_definition("cbl_msgs/msg/FlightEvent").unwrap();
        assert!(text.contains("MSG: std_msgs/Header\n"));
        assert!(text.contains("MSG: builtin_interfaces/Time\n"));
    }

    #[test]
    fn constants_comments_and_arrays_are_not_dependencies() {
        let deps = dependencies(
            "# a/B x\nuint8 A=1\nuint8[] data\nfoo/Bar[4] b\nBaz z\n",
            "p",
        );
        let deps: Vec<_> = deps.into_iter().collect();
        assert_eq!(deps, vec!["foo/Bar".to_string(), "p/Baz".to_string()]);
    }

    #[test]
    fn unknown_type_has_no_definition() {
        assert!(full_definition("nope_msgs/msg/Nothing").is_none());
    }
}
