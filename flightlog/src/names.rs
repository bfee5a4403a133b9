//! File names made from untrusted strings (flight ids, file stems).

/// A file name made from an untrusted string (a flight id, a file stem): letters, digits and
/// `-_.+=@` kept, every other character (`/`, `\`, NUL, controls, spaces, …) as `_`, `..` as
/// `_.`, at most 120 bytes, and never empty, `.` or hidden. Safe to join to a directory.
pub fn safe_file_name(untrusted: &str) -> String {
    let mut name: String = untrusted
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || "-_.+=@".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    while name.contains("..") {
        name = name.replace("..", "_.");
    }
    if name.starts_with('.') {
        name.insert(0, '_');
    }
    if name.len() > 120 {
        let mut end = 120;
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        name.truncate(end);
    }
    if name.is_empty() {
        name.push('_');
    }
    name
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    #[test]
    fn untrusted_names_cannot_leave_the_directory() {
        for hostile in [
            "../../etc/passwd",
            "/etc/passwd",
            "..",
            ".",
            "",
            "a\0b",
            ".hidden",
            "x/../../y",
            "...",
            "\u{1b}]0;t\u{7}",
            "C:\\win\\path",
        ] {
            let name = safe_file_name(hostile);
            assert!(
                !name.is_empty() && !name.starts_with('.'),
                "{hostile:?} → {name:?}"
            );
            assert!(
                !name.contains('/') && !name.contains('\\') && !name.contains('\0'),
                "{hostile:?} → {name:?}"
            );
            assert!(!name.contains(".."), "{hostile:?} → {name:?}");
            assert!(
                !name.chars().any(char::is_control),
                "{hostile:?} → {name:?}"
            );
            let joined = Path::new("/out").join(format!("{name}.mcap"));
            assert_eq!(joined.parent(), Some(Path::new("/out")), "{hostile:?}");
        }
        assert_eq!(safe_file_name("sim-f0-c15-s0-v"), "sim-f0-c15-s0-v");
        assert_eq!(safe_file_name("flight v1 (2)"), "flight_v1__2_");
        assert_eq!(safe_file_name("vol-ü"), "vol-ü");
        assert!(safe_file_name(&"é".repeat(100)).len() <= 120);
    }
}
