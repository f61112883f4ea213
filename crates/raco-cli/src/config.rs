//! The TOML configuration file (`--config FILE`) and `--show-config`.
//!
//! A file holds one table per subcommand (`[eval]`, `[score]`, ...) whose keys are the
//! subcommand's long option names (`split = "val_unseen"`, `bootstrap-seed = 3`,
//! `no-bundle = true`); top-level keys are shared by every subcommand that has that option
//! (`data = "/data/citynav"`, `threads = 4`), and a subcommand's table wins over them. The file
//! is translated into command-line options placed before the user's own, and clap is told that
//! an option given twice keeps its last value, so the command line overrides the file. Every
//! value goes through the option's own parser, so the file accepts exactly what the command
//! line accepts; an unknown table or key, a wrong TOML type or a bad value is an error naming
//! the file, the table and the key.
//!
//! The effective configuration of a run is rendered as canonical TOML (keys sorted, defaults
//! included, unset options left out); `--show-config` prints it and its sha256 is the config
//! hash of the provenance. Options that only say where results go or how fast they are made
//! ([`NOT_HASHED`], and the global `--threads`, `-q`, `-v`) are shown but not hashed: they
//! change no result.

use std::collections::BTreeMap;
use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{ArgAction, ArgMatches, Command};
use lguvi_core::model::one_line;

/// Options that never change a result: where it is written, in which format, whether the
/// cache is reused. They appear in `--show-config` but not in the config hash.
pub const NOT_HASHED: [&str; 8] = [
    "json",
    "runs",
    "record",
    "record-backbone",
    "checkpoint",
    "out",
    "format",
    "no-cache",
];

/// Global options a file may set (top level or in a subcommand's table).
const FILE_GLOBALS: [&str; 1] = ["threads"];

/// Global options that are never part of a subcommand's configuration.
const GLOBALS: [&str; 5] = ["threads", "quiet", "verbose", "config", "show-config"];

/// The TOML type an option's values take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Flag,
    Integer,
    Float,
    Text,
}

fn kind(arg: &clap::Arg) -> Kind {
    use std::any::TypeId;
    if matches!(arg.get_action(), ArgAction::SetTrue) {
        return Kind::Flag;
    }
    let t = arg.get_value_parser().type_id();
    let ints = [
        TypeId::of::<u64>(),
        TypeId::of::<usize>(),
        TypeId::of::<u32>(),
        TypeId::of::<u8>(),
        TypeId::of::<i64>(),
    ];
    if ints.iter().any(|i| t == *i) {
        Kind::Integer
    } else if t == TypeId::of::<f64>() {
        Kind::Float
    } else {
        Kind::Text
    }
}

fn type_name(v: &toml::Value) -> &'static str {
    v.type_str()
}

/// Where `--config FILE` and the subcommand are in the raw arguments. Only global options can
/// come before the subcommand, and of those only `--config` and `--threads` take a value.
fn scan(cmd: &Command, raw: &[OsString]) -> (Option<PathBuf>, Option<(usize, String)>) {
    let mut config = None;
    let mut sub = None;
    let mut i = 1;
    while i < raw.len() {
        let a = raw[i].to_string_lossy();
        if a == "--" {
            break;
        }
        if a == "--config" {
            config = raw.get(i + 1).map(PathBuf::from);
            i += 2;
            continue;
        }
        if let Some(p) = a.strip_prefix("--config=") {
            config = Some(PathBuf::from(p));
        } else if a == "--threads" && sub.is_none() {
            i += 2;
            continue;
        } else if sub.is_none() && !a.starts_with('-') {
            if cmd.find_subcommand(a.as_ref()).is_none() {
                // Not a subcommand: let clap say so.
                return (config, None);
            }
            sub = Some((i, a.into_owned()));
        }
        i += 1;
    }
    (config, sub)
}

fn read_table(path: &Path) -> anyhow::Result<toml::Table> {
    let bytes = lguvi_core::source::read_input(path, lguvi_core::source::InputKind::Config)
        .with_context(|| format!("cannot read the config file {}", path.display()))?;
    let text = String::from_utf8(bytes)
        .map_err(|e| anyhow::anyhow!("config file is not UTF-8 ({e}): {}", path.display()))?;
    text.parse::<toml::Table>().map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].lines().count().max(1))
            .unwrap_or(1);
        anyhow::anyhow!(
            "config line {line}: not valid TOML ({}): {}",
            e.message().trim().replace('\n', " "),
            path.display()
        )
    })
}

fn find_arg<'a>(cmd: &'a Command, key: &str) -> Option<&'a clap::Arg> {
    // An option's old spelling (a hidden alias, e.g. synth's `scale`) is a key too.
    cmd.get_arguments().find(|a| {
        (a.get_long() == Some(key) || a.get_all_aliases().is_some_and(|v| v.contains(&key)))
            && !GLOBALS.contains(&key)
    })
}

/// Where a key sits, for messages; the file's own names are kept on one line (a quoted TOML key
/// may hold a newline).
fn place(table: &str, key: &str) -> String {
    let (table, key) = (one_line(table), one_line(key));
    if table.is_empty() {
        format!("top-level key `{key}`")
    } else {
        format!("[{table}] key `{key}`")
    }
}

/// The command-line options one `key = value` of the file stands for, checked by the option's
/// own parser.
fn to_args(
    cmd: &Command,
    sub: &Command,
    table: &str,
    key: &str,
    value: &toml::Value,
    file: &Path,
) -> anyhow::Result<Vec<OsString>> {
    let arg = match find_arg(sub, key) {
        Some(a) => a,
        None if FILE_GLOBALS.contains(&key) => cmd
            .get_arguments()
            .find(|a| a.get_long() == Some(key))
            .context("a global option is missing")?,
        None => {
            let mut known: Vec<&str> = sub
                .get_arguments()
                .filter_map(clap::Arg::get_long)
                .filter(|l| !GLOBALS.contains(l) && *l != "help")
                .chain(FILE_GLOBALS)
                .collect();
            known.sort_unstable();
            bail!(
                "config {}: unknown option of `{}` (known: {}): {}",
                place(table, key),
                sub.get_name(),
                known.join(", "),
                file.display()
            )
        }
    };
    let wrong = |want: &str| {
        anyhow::anyhow!(
            "config {}: expected {want}, found {} ({value}): {}",
            place(table, key),
            type_name(value),
            file.display()
        )
    };
    let flag = format!("--{key}");
    let text = match (kind(arg), value) {
        (Kind::Flag, toml::Value::Boolean(true)) => return Ok(vec![flag.into()]),
        (Kind::Flag, toml::Value::Boolean(false)) => return Ok(Vec::new()),
        (Kind::Flag, _) => return Err(wrong("a boolean")),
        (Kind::Integer, toml::Value::Integer(i)) => i.to_string(),
        // Seeds beyond 2^63 - 1 do not fit a TOML integer.
        (Kind::Integer, toml::Value::String(s)) => s.clone(),
        (Kind::Integer, _) => return Err(wrong("an integer")),
        (Kind::Float, toml::Value::Float(f)) => f.to_string(),
        (Kind::Float, toml::Value::Integer(i)) => i.to_string(),
        (Kind::Float, _) => return Err(wrong("a number")),
        (Kind::Text, toml::Value::String(s)) => s.clone(),
        (Kind::Text, _) => return Err(wrong("a string")),
    };
    // The option's own parser, alone in a throwaway command (clap keeps `parse_ref` private).
    let probe = Command::new("raco-cli").no_binary_name(true).arg(
        clap::Arg::new("value")
            .value_name("VALUE")
            .allow_hyphen_values(true)
            .value_parser(arg.get_value_parser().clone()),
    );
    if let Err(e) = probe.try_get_matches_from([OsStr::new(&text)]) {
        let msg = e.to_string().replace(" for '[VALUE]'", "");
        let first = msg.lines().next().unwrap_or_default();
        bail!(
            "config {}: {}: {}",
            place(table, key),
            first.trim_start_matches("error: "),
            file.display()
        );
    }
    Ok(vec![flag.into(), text.into()])
}

/// The arguments with the config file's options for the subcommand inserted right after the
/// subcommand's name, so that the user's own options (later) override them.
pub fn expand(cmd: &mut Command, raw: Vec<OsString>) -> anyhow::Result<Vec<OsString>> {
    cmd.build();
    let (file, sub) = scan(cmd, &raw);
    let Some(file) = file else {
        return Ok(raw);
    };
    let table = read_table(&file)?;
    let names: Vec<String> = cmd
        .get_subcommands()
        .map(|s| s.get_name().to_string())
        .filter(|n| n != "help")
        .collect();
    // Check the whole file, whichever subcommand runs now: a typo in [score] should not wait
    // for the day `score` is run.
    let mut shared = Vec::new();
    for (k, v) in &table {
        if let toml::Value::Table(t) = v {
            let Some(sc) = cmd.find_subcommand(k) else {
                bail!(
                    "config table [{}]: not a subcommand (tables: {}): {}",
                    one_line(k),
                    names.join(", "),
                    file.display()
                );
            };
            for (key, value) in t {
                to_args(cmd, sc, k, key, value, &file)?;
            }
        } else {
            let users: Vec<&Command> = cmd
                .get_subcommands()
                .filter(|s| find_arg(s, k).is_some())
                .collect();
            if users.is_empty() && !FILE_GLOBALS.contains(&k.as_str()) {
                bail!(
                    "config top-level key `{}`: not an option of any subcommand: {}",
                    one_line(k),
                    file.display()
                );
            }
            for sc in users {
                to_args(cmd, sc, "", k, v, &file)?;
            }
            shared.push((k, v));
        }
    }
    let Some((at, name)) = sub else {
        return Ok(raw);
    };
    let sc = cmd
        .find_subcommand(&name)
        .context("the subcommand disappeared")?;
    let own = match table.get(&name) {
        Some(toml::Value::Table(t)) => Some(t),
        _ => None,
    };
    let mut inserted = Vec::new();
    for (k, v) in shared {
        let overridden = own.is_some_and(|t| t.contains_key(k));
        if !overridden && (find_arg(sc, k).is_some() || FILE_GLOBALS.contains(&k.as_str())) {
            inserted.extend(to_args(cmd, sc, "", k, v, &file)?);
        }
    }
    for (k, v) in own.into_iter().flatten() {
        inserted.extend(to_args(cmd, sc, &name, k, v, &file)?);
    }
    let mut out: Vec<OsString> = raw[..=at].to_vec();
    out.extend(inserted);
    out.extend(raw[at + 1..].iter().cloned());
    Ok(out)
}

/// The effective configuration of one subcommand run: every option with its value (defaults
/// included, unset options absent), by long name.
pub struct Effective {
    pub command: String,
    pub values: BTreeMap<String, toml::Value>,
    pub unset: Vec<String>,
}

impl Effective {
    pub fn from_matches(sub: &Command, m: &ArgMatches) -> anyhow::Result<Effective> {
        let mut values = BTreeMap::new();
        let mut unset = Vec::new();
        for arg in sub.get_arguments() {
            let Some(long) = arg.get_long() else { continue };
            if GLOBALS.contains(&long) || long == "help" || long == "version" {
                continue;
            }
            let id = arg.get_id().as_str();
            let value = match kind(arg) {
                Kind::Flag => Some(toml::Value::Boolean(m.get_flag(id))),
                k => match m.get_raw(id).and_then(|mut r| r.next()) {
                    None => None,
                    Some(raw) => {
                        let s = raw.to_string_lossy().into_owned();
                        Some(match k {
                            Kind::Integer => s
                                .parse::<i64>()
                                .map_or(toml::Value::String(s), toml::Value::Integer),
                            Kind::Float => s
                                .parse::<f64>()
                                .map_or(toml::Value::String(s), toml::Value::Float),
                            _ => toml::Value::String(s),
                        })
                    }
                },
            };
            match value {
                Some(v) => {
                    values.insert(long.to_string(), v);
                }
                None => unset.push(long.to_string()),
            }
        }
        unset.sort();
        Ok(Effective {
            command: sub.get_name().to_string(),
            values,
            unset,
        })
    }

    fn render(&self, hashed_only: bool) -> String {
        let mut s = format!("[{}]\n", self.command);
        for (k, v) in &self.values {
            if hashed_only && NOT_HASHED.contains(&k.as_str()) {
                continue;
            }
            s.push_str(&format!("{k} = {v}\n"));
        }
        s
    }

    /// sha256 (hex) of the canonical configuration without the [`NOT_HASHED`] options.
    pub fn hash(&self) -> String {
        lguvi_core::hash::sha256_hex(self.render(true).as_bytes())
    }

    /// The seeds of the run: every `*-seed` option.
    pub fn seeds(&self) -> BTreeMap<String, u64> {
        self.values
            .iter()
            .filter(|(k, _)| k.ends_with("seed"))
            .filter_map(|(k, v)| {
                let n = match v {
                    toml::Value::Integer(i) => u64::try_from(*i).ok(),
                    toml::Value::String(s) => s.parse().ok(),
                    _ => None,
                }?;
                Some((k.replace('-', "_"), n))
            })
            .collect()
    }

    /// What `--show-config` prints: a TOML file `--config` reads back to the same run.
    pub fn show(&self) -> String {
        let mut s = format!(
            "# raco-cli {} {}: effective configuration (defaults included).\n\
             # Read back with `raco-cli --config FILE {}`; options given on the command line override it.\n\
             # config_hash {} (sha256 of this table without {}).\n",
            env!("CARGO_PKG_VERSION"),
            self.command,
            self.command,
            self.hash(),
            NOT_HASHED.join(", ")
        );
        s.push_str(&self.render(false));
        for u in &self.unset {
            s.push_str(&format!("# {u}: not set\n"));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd() -> Command {
        Command::new("t")
            .arg(
                clap::Arg::new("threads")
                    .long("threads")
                    .global(true)
                    .value_parser(clap::value_parser!(usize)),
            )
            .arg(
                clap::Arg::new("config")
                    .long("config")
                    .global(true)
                    .value_parser(clap::value_parser!(PathBuf)),
            )
            .subcommand(
                Command::new("run")
                    .arg(
                        clap::Arg::new("seed")
                            .long("seed")
                            .default_value("0")
                            .value_parser(clap::value_parser!(u64)),
                    )
                    .arg(
                        clap::Arg::new("fast")
                            .long("fast")
                            .action(ArgAction::SetTrue),
                    )
                    .arg(clap::Arg::new("name").long("name")),
            )
            .args_override_self(true)
    }

    fn argv(v: &[&str]) -> Vec<OsString> {
        v.iter().map(OsString::from).collect()
    }

    fn with_file(text: &str, args: &[&str]) -> anyhow::Result<Vec<String>> {
        let dir = tempfile::tempdir()?;
        let f = dir.path().join("c.toml");
        std::fs::write(&f, text)?;
        let mut raw = argv(args);
        raw.insert(1, "--config".into());
        raw.insert(2, f.into_os_string());
        let out = expand(&mut cmd(), raw)?;
        Ok(out
            .into_iter()
            .skip(3)
            .map(|s| s.to_string_lossy().into_owned())
            .collect())
    }

    #[test]
    fn file_options_come_first_so_the_command_line_wins() {
        let out = with_file(
            "threads = 2\n[run]\nseed = 7\nfast = true\nname = \"x\"\n",
            &["t", "run", "--seed", "9"],
        )
        .unwrap();
        assert_eq!(
            out,
            [
                "run",
                "--threads",
                "2",
                "--fast",
                "--name",
                "x",
                "--seed",
                "7",
                "--seed",
                "9"
            ]
        );
        let mut c = cmd();
        let m = c
            .try_get_matches_from_mut(["t", "run", "--seed", "7", "--seed", "9"])
            .unwrap();
        let sub = m.subcommand_matches("run").unwrap();
        assert_eq!(sub.get_one::<u64>("seed"), Some(&9));
    }

    #[test]
    fn a_quoted_key_with_a_newline_keeps_the_error_on_one_line() {
        for text in [
            "[run]\n\"se\\nde\" = 1\n",
            "\"a\\nb\" = 1\n",
            "[\"r\\nun\"]\nseed = 1\n",
        ] {
            let e = with_file(text, &["t", "run"]).unwrap_err().to_string();
            assert!(!e.contains('\n'), "{e:?}");
            assert!(e.contains("\\n"), "{e:?}");
        }
    }

    #[test]
    fn unknown_keys_wrong_types_and_bad_values_name_file_table_and_key() {
        let e = with_file("[run]\nsede = 1\n", &["t", "run"]).unwrap_err();
        let e = e.to_string();
        assert!(
            e.contains("[run] key `sede`") && e.contains("c.toml"),
            "{e}"
        );
        let e = with_file("[run]\nseed = \"x\"\n", &["t", "run"]).unwrap_err();
        assert!(
            e.to_string().contains("[run] key `seed`: invalid value"),
            "{e}"
        );
        let e = with_file("[run]\nfast = 1\n", &["t", "run"]).unwrap_err();
        assert!(
            e.to_string().contains("expected a boolean, found integer"),
            "{e}"
        );
        let e = with_file("[walk]\nseed = 1\n", &["t", "run"]).unwrap_err();
        assert!(e.to_string().contains("[walk]: not a subcommand"), "{e}");
        let e = with_file("[run\n", &["t", "run"]).unwrap_err();
        assert!(
            e.to_string().contains("config line 1: not valid TOML"),
            "{e}"
        );
        assert!(!e.to_string().contains('\n'), "{e}");
    }

    #[test]
    fn the_hash_ignores_output_options_and_covers_the_rest() {
        let e = |pairs: &[(&str, toml::Value)]| Effective {
            command: "eval".into(),
            values: pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect(),
            unset: Vec::new(),
        };
        let a = e(&[("split", "val_seen".into()), ("json", "a.json".into())]);
        let b = e(&[("split", "val_seen".into()), ("json", "b.json".into())]);
        let c = e(&[("split", "val_unseen".into()), ("json", "a.json".into())]);
        assert_eq!(a.hash(), b.hash());
        assert_ne!(a.hash(), c.hash());
        let s = e(&[
            ("sim-seed", toml::Value::Integer(3)),
            ("bootstrap-seed", toml::Value::Integer(0)),
        ]);
        assert_eq!(
            s.seeds().into_iter().collect::<Vec<_>>(),
            [
                ("bootstrap_seed".to_string(), 0),
                ("sim_seed".to_string(), 3)
            ]
        );
    }
}
