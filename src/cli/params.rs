//! `vibromap params`: print the full parameter set (the defaults, or a `--config` file resolved
//! against them) as TOML, so a user starts an override file from the real keys and values.

use crate::model::Params;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter overrides to resolve against the defaults (TOML; any subset of the keys).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let params = match &a.config {
        Some(p) => Params::from_toml_file(p)?,
        None => Params::default(),
    };
    print!("{}", to_commented_toml(&params)?);
    Ok(())
}

/// The parameters as TOML with a header saying where the keys are explained.
pub fn to_commented_toml(p: &Params) -> anyhow::Result<String> {
    let body = toml::to_string_pretty(p)?;
    Ok(format!(
        "# vibromap parameters (SI units, eliminator angles in degrees); keys and allowed values: docs/PARAMETERS.md\n\
         # Any subset of these keys is a valid --config file; in a study file they sit under [params.*].\n{body}"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_parameters_read_back_to_the_same_values() {
        let mut p = Params::default();
        p.feed.mass = 37.5;
        p.feed.contact = crate::model::ContactLaw::SpringDashpot;
        let text = to_commented_toml(&p).unwrap();
        assert!(
            text.contains("[feed]") && text.contains("contact = \"spring-dashpot\""),
            "{text}"
        );
        assert_eq!(Params::from_toml_str(&text).unwrap(), p);
    }
}
