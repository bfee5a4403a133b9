//! `cbl security create-keystore / create-enclave`: the layout of `ros2 security`, files that
//! OpenSSL verifies, one line for what cannot be done. (Fast DDS's security plugins take the
//! keystore in tests/interop/test_fastdds.py.)

use std::path::Path;
use std::process::Command;

use crate::{cbl, stderr, stdout};

fn openssl(args: &[&str], dir: &Path) -> Option<std::process::Output> {
    Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()
}

#[test]
fn a_keystore_and_enclaves_in_the_layout_of_ros2_security_that_openssl_verifies() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    let ks_arg = ks.to_str().unwrap();
    let made = cbl(["security", "create-keystore", ks_arg, "--domain", "5"]);
    assert!(made.status.success(), "{}", stderr(&made));
    assert_eq!(stdout(&made).lines().count(), 8, "{}", stdout(&made));
    let enclave = cbl(["security", "create-enclave", ks_arg, "/cbl/pilot", "--json"]);
    assert!(enclave.status.success(), "{}", stderr(&enclave));
    let json: serde_json::Value = serde_json::from_slice(&enclave.stdout).unwrap();
    assert_eq!(json["written"].as_array().unwrap().len(), 7, "{json}");
    let dir = ks.join("enclaves/cbl/pilot");
    // The names rmw and the DDS Security plugins read.
    for f in [
        "cert.pem",
        "key.pem",
        "identity_ca.cert.pem",
        "permissions_ca.cert.pem",
        "governance.p7s",
        "permissions.p7s",
        "permissions.xml",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    use std::os::unix::fs::PermissionsExt;
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&dir.join("key.pem")), 0o600);
    assert_eq!(mode(&ks.join("private/ca.key.pem")), 0o600);
    assert_eq!(mode(&dir.join("cert.pem")), 0o644);
    let governance = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    assert!(governance.contains("<id>5</id>") && governance.contains("<rtps_protection_kind>SIGN"));
    let Some(verify) = openssl(
        &["verify", "-CAfile", "identity_ca.cert.pem", "cert.pem"],
        &dir,
    ) else {
        eprintln!("openssl not installed: the OpenSSL checks skipped");
        return;
    };
    assert!(
        stdout(&verify).contains("cert.pem: OK"),
        "{}",
        stderr(&verify)
    );
    for signed in ["governance.p7s", "permissions.p7s"] {
        let v = openssl(
            &[
                "smime",
                "-verify",
                "-in",
                signed,
                "-CAfile",
                "permissions_ca.cert.pem",
                "-out",
                "/dev/null",
            ],
            &dir,
        )
        .unwrap();
        assert!(v.status.success(), "{signed}: {}", stderr(&v));
    }
    let subject = openssl(
        &["x509", "-in", "cert.pem", "-noout", "-subject", "-issuer"],
        &dir,
    )
    .unwrap();
    let text = stdout(&subject);
    assert!(
        text.contains("CN = /cbl/pilot") && text.contains("CN = sros2CA"),
        "{text}"
    );
    let key = openssl(&["pkey", "-in", "key.pem", "-noout", "-text"], &dir).unwrap();
    assert!(stdout(&key).contains("prime256v1"), "{}", stdout(&key));
}

#[test]
fn what_cannot_be_made_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("ks");
    let ks_arg = ks.to_str().unwrap();
    let not_yet = cbl(["security", "create-enclave", ks_arg, "/cbl/pilot"]);
    assert_eq!(not_yet.status.code(), Some(1));
    assert!(
        stderr(&not_yet).contains("not a keystore"),
        "{}",
        stderr(&not_yet)
    );
    assert!(
        cbl(["security", "create-keystore", ks_arg])
            .status
            .success()
    );
    for (args, says) in [
        (vec!["create-keystore", ks_arg], "already a keystore"),
        (
            vec!["create-enclave", ks_arg, "pilot"],
            "a name is a ROS namespace",
        ),
        (
            vec!["create-enclave", ks_arg, "/cbl/../x"],
            "a name is a ROS namespace",
        ),
    ] {
        let out = cbl([&["security"][..], &args].concat());
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}

/// `cbl` with `args` and these `ROS_SECURITY_*` variables (the others removed).
fn cbl_secured(args: &[&str], vars: &[(&str, &str)]) -> std::process::Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_cbl"));
    command.args(args).env_remove("RUST_BACKTRACE");
    for var in [
        "ROS_SECURITY_ENABLE",
        "ROS_SECURITY_STRATEGY",
        "ROS_SECURITY_KEYSTORE",
        "ROS_SECURITY_ENCLAVE_OVERRIDE",
    ] {
        command.env_remove(var);
    }
    command.envs(vars.iter().copied());
    command.output().unwrap()
}

#[test]
fn under_enforce_a_missing_or_bad_enclave_is_one_line_and_nothing_joins() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    let ks_arg = ks.to_str().unwrap();
    assert!(
        cbl(["security", "create-keystore", ks_arg])
            .status
            .success()
    );
    assert!(
        cbl(["security", "create-enclave", ks_arg, "/cbl/fly"])
            .status
            .success()
    );
    assert!(
        cbl(["security", "create-enclave", ks_arg, "/cbl/sim"])
            .status
            .success()
    );
    std::fs::write(ks.join("enclaves/cbl/fly/key.pem"), b"not a key").unwrap();
    let out = tmp.path().join("never.mcap");
    let out_arg = out.to_str().unwrap();
    // Loopback only: should one of these join, nothing leaves the machine.
    let fly = [
        "fly",
        "--source",
        "ros2:/camera",
        "--loopback",
        "--wait",
        "1",
        "-o",
        out_arg,
    ];
    let serve = ["sim", "serve", "--loopback", "--duration", "1"];
    type Case<'a> = (Vec<&'a str>, Vec<(&'a str, &'a str)>, &'a str);
    let cases: Vec<Case> = vec![
        (
            [
                &fly[..],
                &["--keystore", ks_arg, "--enclave", "/cbl/nobody"],
            ]
            .concat(),
            vec![],
            "enclaves/cbl/nobody: no such directory (under Enforce nothing joins unsecured)",
        ),
        (
            fly.to_vec(),
            vec![
                ("ROS_SECURITY_ENABLE", "true"),
                ("ROS_SECURITY_STRATEGY", "Enforce"),
            ],
            "security is on (ROS_SECURITY_ENABLE=true) but no keystore is named: set \
             ROS_SECURITY_KEYSTORE or --keystore",
        ),
        (
            fly.to_vec(),
            vec![
                ("ROS_SECURITY_ENABLE", "true"),
                ("ROS_SECURITY_STRATEGY", "Enforce"),
                ("ROS_SECURITY_KEYSTORE", ks_arg),
                ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/cbl/fly"),
            ],
            "key.pem is not a PEM private key",
        ),
        (
            [&serve[..], &["--keystore", ks_arg, "--enclave", "/cbl/fly"]].concat(),
            vec![],
            "key.pem is not a PEM private key",
        ),
        (
            [&fly[..], &["--enclave", "/../../etc"]].concat(),
            vec![("ROS_SECURITY_KEYSTORE", ks_arg)],
            "enclave \"/../../etc\" is not a ROS namespace",
        ),
    ];
    for (args, vars, want) in cases {
        let run = cbl_secured(&args, &vars);
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!out.exists());
    }
}
