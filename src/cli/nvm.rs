//! `strapcal nvm`: a block's NVM image for production (`docs/nvm.md`), and the decoding of an
//! image file with its metadata checked against the database.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::config::Config;
use crate::model_image::export::{self, ImageFormat};
use crate::model_image::{Builder, software_version};

/// `strapcal nvm SERIAL -o FILE` or `strapcal nvm decode FILE`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct NvmArgs {
    /// Block serial number: export its current model.
    #[arg(required = true)]
    pub serial: Option<String>,
    /// The file to write.
    #[arg(short = 'o', long = "output", required = true)]
    pub output: Option<PathBuf>,
    /// File format.
    #[arg(long, value_enum, default_value_t = ImageFormat::Bin)]
    pub format: ImageFormat,
    /// Database file.
    #[arg(long, default_value = "strapcal.db")]
    pub db: PathBuf,
    /// Station configuration (sensor channel names and nominal scales); the built-in one
    /// otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Decode an image file instead.
    #[command(subcommand)]
    pub decode: Option<NvmCommand>,
}

/// `strapcal nvm decode`.
#[derive(Debug, Subcommand)]
pub enum NvmCommand {
    /// Print an image file's contents (bin, Intel HEX or JSON), check its CRC and layout, and
    /// compare its sets with the database. Exit 1 when the file is invalid or a set does not
    /// match a stored one.
    Decode {
        /// The image file.
        file: PathBuf,
        /// Database file.
        #[arg(long, default_value = "strapcal.db")]
        db: PathBuf,
    },
}

/// Runs `strapcal nvm`.
pub async fn run(args: NvmArgs) -> anyhow::Result<ExitCode> {
    if let Some(NvmCommand::Decode { file, db }) = args.decode {
        return decode(&file, &db).await;
    }
    let (Some(serial), Some(output)) = (args.serial, args.output) else {
        anyhow::bail!("strapcal nvm needs SERIAL and -o FILE (or `strapcal nvm decode FILE`)");
    };
    let serial = super::parse_serial(&serial)?;
    let store = super::open_existing(&args.db).await?;
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::parse("")?,
    };
    let Some(sources) = store.model_sources(&serial).await? else {
        eprintln!(
            "error: no block with serial {serial} and a stored set in {}",
            args.db.display()
        );
        return Ok(ExitCode::from(1));
    };
    let builder = Builder {
        config: &config,
        software_version: software_version(),
    };
    let model = match builder.build(&sources) {
        Ok(model) => model,
        Err(e) => {
            eprintln!("error: {serial}: {e}");
            return Ok(ExitCode::from(1));
        }
    };
    let image = model.encode()?;
    let bytes = export::render(&image, &model, args.format)?;
    std::fs::write(&output, bytes).with_context(|| format!("writing {}", output.display()))?;
    println!(
        "{serial}: {} bytes, CRC-32C 0x{:08X} ({model}) -> {}",
        image.len(),
        u32::from_le_bytes(image[12..16].try_into().expect("header")),
        output.display()
    );
    Ok(ExitCode::SUCCESS)
}

async fn decode(file: &Path, db: &Path) -> anyhow::Result<ExitCode> {
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let path = file.display().to_string();
    let (image, model) = match export::decode_file(&bytes, &path) {
        Ok(decoded) => decoded,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok(ExitCode::from(1));
        }
    };
    println!(
        "{path}: NVM image layout {}, {} bytes, CRC-32C 0x{:08X} (verified)",
        strapcal_drivers::nvm::LAYOUT_VERSION,
        image.len(),
        u32::from_le_bytes(image[12..16].try_into().expect("header"))
    );
    println!(
        "{}",
        serde_json::to_string_pretty(&export::model_json(&model))?
    );
    if !db.exists() {
        eprintln!(
            "error: database {} does not exist: the sets cannot be checked",
            db.display()
        );
        return Ok(ExitCode::from(1));
    }
    let store = super::open_existing(db).await?;
    let checks = export::check_against(&store, &model).await?;
    let mut ok = !checks.is_empty();
    for c in &checks {
        println!(
            "{} set {}: {}{}",
            c.kind.name(),
            c.set_id,
            c.verdict,
            if c.current {
                ", current"
            } else {
                ", not current"
            }
        );
        ok &= c.verdict == "matches";
    }
    if !ok {
        eprintln!(
            "error: {path} does not match the sets stored in {} for {}",
            db.display(),
            model.metadata.serial
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
