//! Configs for the closed-loop tests: a shipped file with keys changed, parsed as a user's
//! file would be.

use heli_config::Config;

/// `configs/<name>` with `edits` applied: each `(section, key, value)` sets `[section] key`
/// (a TOML value as text); a `None` value removes the key.
pub fn shipped_with(name: &str, edits: &[(&str, &str, Option<&str>)]) -> Config {
    let path = super::root().join("configs").join(name);
    let text = std::fs::read_to_string(&path).expect("shipped config");
    let mut table: toml::Table = toml::from_str(&text).expect("shipped config is TOML");
    for (section, key, value) in edits {
        let mut target = &mut table;
        for part in section.split('.').filter(|p| !p.is_empty()) {
            target = target
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("a table");
        }
        match value {
            Some(v) => {
                let parsed: toml::Table =
                    toml::from_str(&format!("x = {v}")).expect("a TOML value");
                target.insert((*key).to_owned(), parsed["x"].clone());
            }
            None => {
                target.remove(*key);
            }
        }
    }
    Config::parse(
        &toml::to_string(&table).expect("serialisable"),
        &format!("{name} (edited)"),
    )
    .expect("a valid config")
}
