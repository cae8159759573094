//! The Zenoh key expressions the bridge publishes on: `<prefix>/<cell>/<kind>`.

use anyhow::{Context, Result, bail};

/// Characters Zenoh reserves in key expressions (wildcards, selectors, verbatim chunks).
const RESERVED: &[char] = &['*', '$', '?', '#'];

/// Checks a cell name: one key chunk, so `evgest/<cell>/**` and `evgest/*/action` select it.
pub fn check_cell(cell: &str) -> Result<()> {
    if cell.is_empty() {
        bail!("--cell is empty: name the work cell, e.g. --cell cell1");
    }
    if cell.contains('/') {
        bail!("--cell '{cell}' contains '/': a cell is one key chunk (use e.g. line1-cell2)");
    }
    if let Some(c) = cell
        .chars()
        .find(|c| RESERVED.contains(c) || c.is_whitespace())
    {
        bail!(
            "--cell '{cell}' contains '{c}': Zenoh reserves * $ ? # in key expressions \
             (whitespace is refused too); use letters, digits, '-', '_' or '.'"
        );
    }
    Ok(())
}

/// Checks a key prefix: one or more key chunks without wildcards.
pub fn check_prefix(prefix: &str) -> Result<()> {
    if prefix.is_empty() || prefix.starts_with('/') || prefix.ends_with('/') {
        bail!(
            "--key-prefix '{prefix}': give chunks like 'evgest' or 'site/evgest', no leading or trailing '/'"
        );
    }
    if prefix.split('/').any(str::is_empty) {
        bail!("--key-prefix '{prefix}' has an empty chunk ('//')");
    }
    if let Some(c) = prefix
        .chars()
        .find(|c| RESERVED.contains(c) || c.is_whitespace())
    {
        bail!("--key-prefix '{prefix}' contains '{c}': Zenoh reserves * $ ? # in key expressions");
    }
    Ok(())
}

/// The four keys of one cell.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    pub cell: String,
    pub classification: String,
    pub action: String,
    pub next: String,
    pub status: String,
    /// The liveliness token: present while the bridge runs, gone when it stops or dies.
    pub alive: String,
}

impl Keys {
    pub fn new(prefix: &str, cell: &str) -> Result<Keys> {
        check_prefix(prefix)?;
        check_cell(cell)?;
        let key = |kind: &str| -> Result<String> {
            let k = format!("{prefix}/{cell}/{kind}");
            // Zenoh's own canonical-form check, for anything the rules above miss.
            zenoh::key_expr::KeyExpr::try_from(k.clone())
                .map_err(crate::session::zenoh_error)
                .with_context(|| format!("key expression '{k}'"))?;
            Ok(k)
        };
        Ok(Keys {
            cell: cell.to_string(),
            classification: key("classification")?,
            action: key("action")?,
            next: key("next")?,
            status: key("status")?,
            alive: key("bridge")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_of_a_cell() {
        let k = Keys::new("evgest", "cell1").unwrap();
        assert_eq!(k.classification, "evgest/cell1/classification");
        assert_eq!(k.action, "evgest/cell1/action");
        assert_eq!(k.next, "evgest/cell1/next");
        assert_eq!(k.status, "evgest/cell1/status");
        let k = Keys::new("site-a/evgest", "line_2.cell-3").unwrap();
        assert_eq!(k.status, "site-a/evgest/line_2.cell-3/status");
    }

    #[test]
    fn bad_cells_and_prefixes_are_refused_with_the_reason() {
        for (cell, why) in [
            ("", "empty"),
            ("a/b", "'/'"),
            ("*", "'*'"),
            ("cell$1", "'$'"),
            ("c?", "'?'"),
            ("c#", "'#'"),
            ("my cell", "' '"),
        ] {
            let e = Keys::new("evgest", cell).unwrap_err().to_string();
            assert!(e.contains(why), "{cell:?}: {e}");
        }
        for prefix in ["", "/evgest", "evgest/", "a//b", "ev*", "ev gest"] {
            assert!(Keys::new(prefix, "cell1").is_err(), "{prefix:?}");
        }
    }
}
