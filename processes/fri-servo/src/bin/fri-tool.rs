//! `fri-tool`: cross-check tool for FRI 1.x datagrams (fri-1x.md §3–4).
//!
//! - `fri-tool decode FILE` prints one JSON object with `"kind": "msr"|"cmd"` and every field under
//!   its C name, nested as the C structs are.
//! - `fri-tool encode-msr JSON OUT` / `fri-tool encode-cmd JSON OUT` write the datagram from the
//!   same JSON (`kind` is ignored, missing fields are zero, `packetSize`/`datagramId` default to
//!   the correct values).
//!
//! Floats are printed as the f64 of the f32 value, so they parse back to the same f32; non-finite
//! values are strings (`"NaN"`, `"inf"`, `"-inf"`, or raw bits `"0x7fc00001"`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use serde::Serialize;
use shared_types::fri::{
    CMD_SIZE, Cmd, FRI_DATAGRAM_ID_CMD, FRI_DATAGRAM_ID_MSR, MSR_SIZE, Msr, decode_cmd, decode_msr,
    encode_cmd, encode_msr,
};

#[derive(Parser)]
#[command(
    name = "fri-tool",
    version = shared_types::provenance::VERSION_LINE,
    about = "Decode and encode FRI 1.x datagrams (KUKA LWR4 / KRC2lr)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print a datagram file (916-byte MSR or 376-byte CMD) as JSON on stdout.
    Decode {
        /// The datagram file.
        file: PathBuf,
    },
    /// Write an MSR datagram (916 bytes) from JSON.
    EncodeMsr {
        /// JSON input file (`-` for stdin).
        json: PathBuf,
        /// Output datagram file.
        out: PathBuf,
    },
    /// Write a CMD datagram (376 bytes) from JSON.
    EncodeCmd {
        /// JSON input file (`-` for stdin).
        json: PathBuf,
        /// Output datagram file.
        out: PathBuf,
    },
}

#[derive(Serialize)]
struct Tagged<'a, T: Serialize> {
    kind: &'a str,
    #[serde(flatten)]
    body: &'a T,
}

fn decode(file: &Path) -> Result<String> {
    let bytes =
        std::fs::read(file).with_context(|| format!("unable to read {}", file.display()))?;
    let text = match bytes.len() {
        MSR_SIZE => {
            let m = decode_msr(&bytes)
                .with_context(|| format!("unable to decode {}", file.display()))?;
            serde_json::to_string(&Tagged {
                kind: "msr",
                body: &m,
            })?
        }
        CMD_SIZE => {
            let c = decode_cmd(&bytes)
                .with_context(|| format!("unable to decode {}", file.display()))?;
            serde_json::to_string(&Tagged {
                kind: "cmd",
                body: &c,
            })?
        }
        n => bail!(
            "unable to decode {} since it has {n} bytes; an FRI datagram has {MSR_SIZE} (MSR) or {CMD_SIZE} (CMD) bytes",
            file.display()
        ),
    };
    Ok(text)
}

/// Reads the JSON object, drops `kind`, fills the header defaults.
fn read_json(path: &Path, packet_size: usize, id: u16, kind: &str) -> Result<serde_json::Value> {
    let text = if path == Path::new("-") {
        std::io::read_to_string(std::io::stdin()).context("unable to read JSON from stdin")?
    } else {
        std::fs::read_to_string(path)
            .with_context(|| format!("unable to read {}", path.display()))?
    };
    let mut v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("unable to parse {} as JSON", path.display()))?;
    let obj = v.as_object_mut().with_context(|| {
        format!(
            "unable to use {} since its top level is not a JSON object",
            path.display()
        )
    })?;
    if let Some(k) = obj.remove("kind")
        && k.as_str() != Some(kind)
    {
        tracing::warn!("ignoring \"kind\": {k} (encoding {kind})");
    }
    let head = obj
        .entry("head")
        .or_insert_with(|| serde_json::Value::Object(Default::default()));
    let head = head.as_object_mut().with_context(|| {
        format!(
            "unable to use {} since \"head\" is not a JSON object",
            path.display()
        )
    })?;
    head.entry("packetSize").or_insert(packet_size.into());
    head.entry("datagramId").or_insert(id.into());
    Ok(v)
}

/// Deserializes with the failing key path in the error (e.g. `cmd.jntPos[3]`).
fn from_value<T: serde::de::DeserializeOwned>(
    v: serde_json::Value,
    path: &Path,
    what: &str,
) -> Result<T> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        anyhow::anyhow!(
            "unable to read {what} from {} since key `{}` is invalid: {}",
            path.display(),
            e.path(),
            e.inner()
        )
    })
}

fn encode_msr_file(json: &Path, out: &Path) -> Result<()> {
    let v = read_json(json, MSR_SIZE, FRI_DATAGRAM_ID_MSR, "msr")?;
    let m: Msr = from_value(v, json, "an MSR")?;
    let mut buf = [0u8; MSR_SIZE];
    encode_msr(&m, &mut buf);
    std::fs::write(out, buf).with_context(|| format!("unable to write {}", out.display()))
}

fn encode_cmd_file(json: &Path, out: &Path) -> Result<()> {
    let v = read_json(json, CMD_SIZE, FRI_DATAGRAM_ID_CMD, "cmd")?;
    let c: Cmd = from_value(v, json, "a CMD")?;
    let mut buf = [0u8; CMD_SIZE];
    encode_cmd(&c, &mut buf);
    std::fs::write(out, buf).with_context(|| format!("unable to write {}", out.display()))
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Command::Decode { file } => {
            println!("{}", decode(&file)?);
            Ok(())
        }
        Command::EncodeMsr { json, out } => encode_msr_file(&json, &out),
        Command::EncodeCmd { json, out } => encode_cmd_file(&json, &out),
    }
}

fn main() -> ExitCode {
    let cli: Cli = rt_config::cli::parse();
    rt_config::lifecycle::run_main("fri-tool", || run(cli))
}
