//! Joining a secured ROS 2 graph (SROS2, DDS Security) the way rcl decides it: from
//! `ROS_SECURITY_ENABLE`, `ROS_SECURITY_STRATEGY`, `ROS_SECURITY_KEYSTORE` and
//! `ROS_SECURITY_ENCLAVE_OVERRIDE` (or `--keystore` / `--enclave`), the enclave's files read
//! from `KEYSTORE/enclaves/NAME` under rmw's names, checked before anything joins the wire.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// What to do when security is on and the enclave is not there (`ROS_SECURITY_STRATEGY`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// No enclave, no flight: nothing joins unsecured.
    Enforce,
    /// No enclave directory: join unsecured, with a warning (rcl's default).
    Permissive,
}

impl Strategy {
    /// As rcl names it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Enforce => "Enforce",
            Self::Permissive => "Permissive",
        }
    }
}

/// A secured participant's enclave: checked, ready for the DDS Security plugins.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Security {
    /// The enclave's name (`/cbl/fly`).
    pub enclave: String,
    /// Its directory (absolute): identity_ca.cert.pem, cert.pem, key.pem,
    /// permissions_ca.cert.pem, governance.p7s, permissions.p7s.
    pub enclave_dir: PathBuf,
    /// How it was asked for.
    pub strategy: Strategy,
    /// The identity's subject and last day.
    pub identity: keystore::EnclaveIdentity,
}

impl Security {
    /// One line for the flight's metadata and the terminal: `enclave /cbl/fly (CN=/cbl/fly,
    /// valid until …; Enforce)`.
    pub fn describe(&self) -> String {
        format!(
            "enclave {} ({}, valid until {} UTC; {})",
            self.enclave,
            self.identity.subject,
            self.identity.not_after,
            self.strategy.name()
        )
    }
}

/// What the environment and the command line decided.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decision {
    /// Security is off: an unsecured participant.
    Off,
    /// Join secured with this enclave.
    Secured(Security),
    /// Permissive and no enclave: unsecured, and the user is told why.
    Unsecured {
        /// The warning to print.
        warning: String,
    },
}

/// Decides as rcl does: security is on with `ROS_SECURITY_ENABLE=true` or when `keystore` or
/// `enclave` is given on the command line (which also means Enforce); otherwise
/// `ROS_SECURITY_STRATEGY=Enforce` enforces. The keystore is `keystore` or
/// `ROS_SECURITY_KEYSTORE`, the enclave `enclave` or `ROS_SECURITY_ENCLAVE_OVERRIDE` or `/`.
/// `env` reads a variable (`std::env::var` in the binary).
pub fn decide(
    keystore: Option<&Path>,
    enclave: Option<&str>,
    env: &dyn Fn(&str) -> Option<String>,
) -> Result<Decision> {
    let var = |name: &str| env(name).filter(|v| !v.is_empty());
    let on_command_line = keystore.is_some() || enclave.is_some();
    let enabled = on_command_line || var("ROS_SECURITY_ENABLE").as_deref() == Some("true");
    if !enabled {
        return Ok(Decision::Off);
    }
    let strategy = if on_command_line || var("ROS_SECURITY_STRATEGY").as_deref() == Some("Enforce")
    {
        Strategy::Enforce
    } else {
        Strategy::Permissive
    };
    let why_on = if on_command_line {
        "--keystore/--enclave given"
    } else {
        "ROS_SECURITY_ENABLE=true"
    };
    let name = enclave
        .map(str::to_string)
        .or_else(|| var("ROS_SECURITY_ENCLAVE_OVERRIDE"))
        .unwrap_or_else(|| "/".to_string());
    if !keystore::is_enclave_name(&name) {
        return Err(Error::Security(format!(
            "enclave {name:?} is not a ROS namespace (`/` then names of letters, digits and \
             `_` separated by `/`, e.g. /cbl/fly)"
        )));
    }
    let Some(store) = keystore
        .map(Path::to_path_buf)
        .or_else(|| var("ROS_SECURITY_KEYSTORE").map(PathBuf::from))
    else {
        let why = format!("security is on ({why_on}) but no keystore is named");
        return match strategy {
            Strategy::Enforce => Err(Error::Security(format!(
                "{why}: set ROS_SECURITY_KEYSTORE or --keystore (under Enforce nothing joins \
                 unsecured)"
            ))),
            Strategy::Permissive => Ok(Decision::Unsecured {
                warning: format!("{why}: joining unsecured (ROS_SECURITY_STRATEGY is not Enforce)"),
            }),
        };
    };
    let dir = keystore::enclave_dir(&store, &name);
    if !dir.is_dir() && strategy == Strategy::Permissive {
        return Ok(Decision::Unsecured {
            warning: format!(
                "security is on ({why_on}) but keystore {} has no enclave {name}: joining \
                 unsecured (ROS_SECURITY_STRATEGY is not Enforce)",
                store.display()
            ),
        });
    }
    let identity = keystore::check_enclave(&dir).map_err(|e| {
        Error::Security(format!(
            "{e}{}",
            if strategy == Strategy::Enforce {
                " (under Enforce nothing joins unsecured)"
            } else {
                ""
            }
        ))
    })?;
    let enclave_dir = dir
        .canonicalize()
        .map_err(|e| Error::Security(format!("enclave {}: {e}", dir.display())))?;
    Ok(Decision::Secured(Security {
        enclave: name,
        enclave_dir,
        strategy,
        identity,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> + use<> {
        let vars: Vec<(String, String)> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |name| vars.iter().find(|(k, _)| k == name).map(|(_, v)| v.clone())
    }

    #[test]
    fn security_is_decided_as_rcl_does() {
        let dir = tempfile::tempdir().unwrap();
        let ks = dir.path().join("ks");
        keystore::create_keystore(&ks, 0).unwrap();
        keystore::create_enclave(&ks, "/cbl/fly", 0).unwrap();
        let ks_text = ks.to_str().unwrap();
        // Off unless enabled.
        assert_eq!(decide(None, None, &env(&[])).unwrap(), Decision::Off);
        let off = env(&[
            ("ROS_SECURITY_ENABLE", "True"),
            ("ROS_SECURITY_KEYSTORE", ks_text),
        ]);
        assert_eq!(decide(None, None, &off).unwrap(), Decision::Off);
        // The environment's enclave.
        let on = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
            ("ROS_SECURITY_KEYSTORE", ks_text),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/cbl/fly"),
        ]);
        let Decision::Secured(s) = decide(None, None, &on).unwrap() else {
            panic!("secured")
        };
        assert_eq!(s.enclave, "/cbl/fly");
        assert_eq!(s.strategy, Strategy::Enforce);
        assert!(s.enclave_dir.join("cert.pem").is_file());
        assert!(
            s.describe()
                .starts_with("enclave /cbl/fly (CN=/cbl/fly, valid until ")
        );
        // The command line: enforced, whatever the environment says.
        let Decision::Secured(s) = decide(Some(&ks), Some("/cbl/fly"), &env(&[])).unwrap() else {
            panic!("secured")
        };
        assert_eq!(s.strategy, Strategy::Enforce);
        // Permissive: no enclave there is unsecured with a warning; Enforce: an error.
        let permissive = env(&[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", ks_text),
            ("ROS_SECURITY_ENCLAVE_OVERRIDE", "/cbl/other"),
        ]);
        assert!(matches!(
            decide(None, None, &permissive).unwrap(),
            Decision::Unsecured { warning } if warning.contains("has no enclave /cbl/other")
        ));
        let err = decide(Some(&ks), Some("/cbl/other"), &env(&[]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no such directory") && err.contains("Enforce"),
            "{err}"
        );
        let err = decide(
            None,
            None,
            &env(&[
                ("ROS_SECURITY_ENABLE", "true"),
                ("ROS_SECURITY_STRATEGY", "Enforce"),
            ]),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("no keystore is named"), "{err}");
        // A name that is not a namespace is never a path.
        let err = decide(Some(&ks), Some("/../../etc"), &env(&[]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a ROS namespace"), "{err}");
        // A bad enclave is an error under either strategy.
        std::fs::write(ks.join("enclaves/cbl/fly/key.pem"), b"junk").unwrap();
        let bad = permissive_with(ks_text, "/cbl/fly");
        assert!(decide(None, None, &bad).is_err());
    }

    fn permissive_with(ks: &str, enclave: &str) -> impl Fn(&str) -> Option<String> {
        let (ks, enclave) = (ks.to_string(), enclave.to_string());
        move |name| match name {
            "ROS_SECURITY_ENABLE" => Some("true".into()),
            "ROS_SECURITY_KEYSTORE" => Some(ks.clone()),
            "ROS_SECURITY_ENCLAVE_OVERRIDE" => Some(enclave.clone()),
            _ => None,
        }
    }
}
