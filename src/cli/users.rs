//! `strapcal user …` and `strapcal token …`: the station's users (argon2id passwords) and
//! its machines' API tokens, managed from the command line.
//!
//! Every change writes an audit row with the actor `cli:<os user>` (`$USER`, else
//! `$LOGNAME`). Passwords are never prompted for or taken as arguments (they would land in
//! the shell history and in `ps`): `--password-stdin` reads one line. A new token is printed
//! once, on stdout; only its SHA-256 is stored.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};

use crate::auth::{self, Role};
use crate::storage::{RevokeOutcome, Store};

fn parse_role(text: &str) -> Result<Role, String> {
    text.parse().map_err(|e: auth::UnknownRole| e.to_string())
}

/// The database flag of every user and token command.
#[derive(Debug, Args)]
pub struct DbArg {
    /// Database file.
    #[arg(long, default_value = "strapcal.db")]
    pub db: PathBuf,
}

/// `strapcal user …`
#[derive(Debug, Subcommand)]
pub enum UserCommand {
    /// Add a user who logs in to the web pages with a password.
    Add {
        /// Login name: 1 to 64 of a-z, 0-9, '.', '_', '-'.
        name: String,
        /// viewer (reads), operator (reads and records), engineer (everything).
        #[arg(long, value_parser = parse_role)]
        role: Role,
        /// Read the password (one line, at least 12 characters) from standard input.
        #[arg(long, required = true)]
        password_stdin: bool,
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
    /// Set a user's password (ends the user's sessions).
    Passwd {
        /// Login name.
        name: String,
        /// Read the new password (one line, at least 12 characters) from standard input.
        #[arg(long, required = true)]
        password_stdin: bool,
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
    /// Remove a user (ends the user's sessions; the audit log keeps what they did).
    Remove {
        /// Login name.
        name: String,
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
    /// List the users and their roles.
    List {
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
}

/// `strapcal token …`
#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Create an API token for a machine (`Authorization: Bearer …`), printed once.
    Create {
        /// viewer, operator or engineer.
        #[arg(long, value_parser = parse_role)]
        role: Role,
        /// What the token is for, e.g. "line-3 MES".
        #[arg(long)]
        label: String,
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
    /// Revoke a token (it is refused from then on).
    Revoke {
        /// The token's id (the number in `sct_<id>_…`, shown by `token list`).
        id: i64,
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
    /// List the tokens (never their secrets).
    List {
        /// The database.
        #[command(flatten)]
        db: DbArg,
    },
}

/// The audit actor of this command line: `cli:<os user>`.
fn cli_actor() -> String {
    let user = std::env::var("USER")
        .or_else(|_| std::env::var("LOGNAME"))
        .ok()
        .filter(|u| !u.is_empty())
        .unwrap_or_else(|| "unknown".to_owned());
    format!("cli:{user}")
}

/// One line of standard input, without its line ending, checked as a new password.
fn password_from_stdin() -> anyhow::Result<String> {
    let mut line = String::new();
    std::io::stdin()
        .lock()
        .read_line(&mut line)
        .context("reading the password from standard input")?;
    let password = line.trim_end_matches(['\n', '\r']).to_owned();
    auth::check_new_password(&password)
        .map_err(|problem| anyhow::anyhow!("{problem} (read from standard input)"))?;
    Ok(password)
}

async fn hash(password: String) -> anyhow::Result<String> {
    Ok(tokio::task::spawn_blocking(move || auth::hash_password(&password)).await??)
}

async fn open_existing(db: &Path) -> anyhow::Result<Store> {
    if !db.exists() {
        bail!(
            "database {} does not exist (add a user first with `strapcal user add`, or pass --db)",
            db.display()
        );
    }
    Ok(Store::open(db).await?)
}

/// Runs `strapcal user …`.
pub async fn user(command: UserCommand) -> anyhow::Result<ExitCode> {
    let actor = cli_actor();
    match command {
        UserCommand::Add {
            name,
            role,
            password_stdin: _,
            db: DbArg { db },
        } => {
            auth::check_user_name(&name).map_err(anyhow::Error::msg)?;
            let password = password_from_stdin()?;
            let store = Store::open(&db).await?;
            let phc = hash(password).await?;
            match store.add_user(&name, role, &phc, &actor).await {
                Err(crate::storage::StorageError::UserExists { .. }) => bail!(
                    "a user named {name} already exists in {} (set the password with `strapcal user passwd`)",
                    db.display()
                ),
                result => result?,
            }
            eprintln!("strapcal: user {name} ({role}) added to {}", db.display());
        }
        UserCommand::Passwd {
            name,
            password_stdin: _,
            db: DbArg { db },
        } => {
            let store = open_existing(&db).await?;
            let password = password_from_stdin()?;
            let phc = hash(password).await?;
            if !store.set_password(&name, &phc, &actor).await? {
                bail!("no user named {name} in {}", db.display());
            }
            eprintln!(
                "strapcal: password of {name} changed in {} (their sessions ended)",
                db.display()
            );
        }
        UserCommand::Remove {
            name,
            db: DbArg { db },
        } => {
            let store = open_existing(&db).await?;
            if !store.remove_user(&name, &actor).await? {
                bail!("no user named {name} in {}", db.display());
            }
            eprintln!("strapcal: user {name} removed from {}", db.display());
        }
        UserCommand::List { db: DbArg { db } } => {
            let store = open_existing(&db).await?;
            println!("{:<24} {:<9} {:<28} updated", "name", "role", "created");
            for user in store.users().await? {
                println!(
                    "{:<24} {:<9} {:<28} {}",
                    user.name, user.role, user.created_at, user.updated_at
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `strapcal token …`.
pub async fn token(command: TokenCommand) -> anyhow::Result<ExitCode> {
    let actor = cli_actor();
    match command {
        TokenCommand::Create {
            role,
            label,
            db: DbArg { db },
        } => {
            let label = label.trim();
            if label.is_empty() || label.len() > 200 {
                bail!("--label must be 1 to 200 characters (what the token is for)");
            }
            let store = Store::open(&db).await?;
            let secret = auth::new_token_secret()?;
            let id = store
                .create_token(role, label, &auth::sha256(secret.as_bytes()), &actor)
                .await?;
            println!("{}", auth::format_token(id, &secret));
            eprintln!(
                "strapcal: token {id} ({role}, {label:?}) created in {}; it is shown only \
                 this once and will not be shown again: store it now",
                db.display()
            );
        }
        TokenCommand::Revoke {
            id,
            db: DbArg { db },
        } => {
            let store = open_existing(&db).await?;
            match store.revoke_token(id, &actor).await? {
                RevokeOutcome::Revoked => {
                    eprintln!("strapcal: token {id} revoked in {}", db.display());
                }
                RevokeOutcome::Unknown => bail!("no token with id {id} in {}", db.display()),
                RevokeOutcome::AlreadyRevoked(at) => {
                    bail!("token {id} in {} was already revoked at {at}", db.display())
                }
            }
        }
        TokenCommand::List { db: DbArg { db } } => {
            let store = open_existing(&db).await?;
            println!(
                "{:>4} {:<9} {:<28} {:<28} {:<20} label",
                "id", "role", "created", "revoked", "by"
            );
            for token in store.tokens().await? {
                println!(
                    "{:>4} {:<9} {:<28} {:<28} {:<20} {}",
                    token.id,
                    token.role,
                    token.created_at,
                    token.revoked_at.as_deref().unwrap_or("-"),
                    token.created_by,
                    token.label
                );
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
