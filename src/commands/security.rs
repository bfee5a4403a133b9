//! `cbl security`: SROS2 keystores for a secured ROS 2 graph, in the layout of `ros2 security`.

use std::path::PathBuf;

use anyhow::Result;
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::output::print_json;
use crate::shared::terminal::outln;

/// SROS2 keystores: a CA and enclaves (identities and permissions), as `ros2 security` makes them.
#[derive(clap::Args)]
#[command(after_help = "\
The layout and formats of sros2 0.13 (`ros2 security create_keystore` / `create_enclave`): \
ECDSA P-256 keys (PKCS#8 PEM), SHA-256 X.509 certificates valid 10 years, one CA as identity \
and permissions CA (CN=sros2CA), sros2's default governance (authentication required; \
discovery, liveliness and topics encrypted; RTPS messages signed) and per enclave permissions \
for every topic, service and action of the domain, both signed by the permissions CA as \
S/MIME (`openssl smime -sign -text`). An enclave's directory holds what the DDS Security \
plugins read, under the names rmw uses: point ROS_SECURITY_KEYSTORE at DIR and \
ROS_SECURITY_ENCLAVE_OVERRIDE at NAME (or --ros-args --enclave NAME).

Exit codes: 0 success, 1 error, 2 bad usage.")]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Make a keystore: the CA, the signed governance.
    CreateKeystore(KeystoreArgs),
    /// Make an enclave in a keystore: an identity, signed permissions.
    CreateEnclave(EnclaveArgs),
}

#[derive(clap::Args)]
struct KeystoreArgs {
    /// The keystore directory (created if needed; refused if it is a keystore already).
    dir: PathBuf,
    /// The ROS 2 domain the governance covers (default: ROS_DOMAIN_ID, else 0).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(0..=232))]
    domain: Option<u16>,
    /// Print the files written as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct EnclaveArgs {
    /// The keystore directory (`cbl security create-keystore` makes one).
    dir: PathBuf,
    /// The enclave: a ROS namespace, e.g. /cbl/pilot (the identity's CN).
    name: String,
    /// The ROS 2 domain the permissions cover (default: ROS_DOMAIN_ID, else 0).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(0..=232))]
    domain: Option<u16>,
    /// Print the files written as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl security`.
pub fn run(args: Args) -> Result<Outcome> {
    let (written, json) = match args.command {
        Command::CreateKeystore(a) => {
            let domain = ros2link::WireOptions::domain_from(a.domain)?;
            (keystore::create_keystore(&a.dir, domain)?, a.json)
        }
        Command::CreateEnclave(a) => {
            let domain = ros2link::WireOptions::domain_from(a.domain)?;
            (keystore::create_enclave(&a.dir, &a.name, domain)?, a.json)
        }
    };
    if json {
        print_json(&json!({ "written": written }))?;
    } else {
        for path in &written {
            outln!("{}", path.display());
        }
    }
    Ok(Outcome::Clean)
}
