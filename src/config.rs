//! Reading parameter files (paint and scene TOML) with errors that name the file, the key and the
//! allowed range, and that suggest the nearest known key for a misspelt one.

use std::fmt;

/// A parameter that is missing, malformed or out of range, in a file or on the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    /// Where the value came from: a file path, a preset name or a command-line flag.
    pub origin: String,
    /// The dotted key (`flakes.diameter_um`), or empty when the whole origin is at fault.
    pub key: String,
    /// What is wrong and what would fix it, lowercase.
    pub message: String,
}

impl ParamError {
    pub fn new(origin: impl Into<String>, key: impl Into<String>, message: impl Into<String>) -> Self {
        ParamError { origin: origin.into(), key: key.into(), message: message.into() }
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.origin, self.message)
        } else {
            write!(f, "{}: key `{}`: {}", self.origin, self.key, self.message)
        }
    }
}

impl std::error::Error for ParamError {}

/// Allowed interval of a numeric parameter.
#[derive(Debug, Clone, Copy)]
pub struct Bounds {
    pub lo: f64,
    pub hi: f64,
    /// `true` when `lo` itself is not allowed (a strictly positive quantity).
    pub open_lo: bool,
}

impl Bounds {
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Bounds { lo, hi, open_lo: false }
    }
    pub const fn positive(hi: f64) -> Self {
        Bounds { lo: 0.0, hi, open_lo: true }
    }
    pub fn contains(&self, x: f64) -> bool {
        x.is_finite() && x <= self.hi && if self.open_lo { x > self.lo } else { x >= self.lo }
    }
    /// Checks `x`, naming `origin` and `key` in the error.
    pub fn check(&self, origin: &str, key: &str, x: f64) -> Result<f64, ParamError> {
        if self.contains(x) {
            Ok(x)
        } else {
            Err(ParamError::new(origin, key, format!("{x} is out of range; use a value in {self}")))
        }
    }
}

impl fmt::Display for Bounds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.open_lo { "(" } else { "[" };
        write!(f, "{open}{}, {}]", self.lo, self.hi)
    }
}

/// One TOML table being read; remembers which keys were used so that `finish` can report the rest.
pub struct Section<'a> {
    origin: &'a str,
    path: String,
    table: &'a toml::Table,
    known: Vec<&'static str>,
}

impl<'a> Section<'a> {
    pub fn root(origin: &'a str, table: &'a toml::Table) -> Self {
        Section { origin, path: String::new(), table, known: Vec::new() }
    }

    pub fn origin(&self) -> &'a str {
        self.origin
    }

    /// The dotted name of `key` in this section.
    pub fn key(&self, key: &str) -> String {
        if self.path.is_empty() { key.to_string() } else { format!("{}.{}", self.path, key) }
    }

    fn err(&self, key: &str, message: impl Into<String>) -> ParamError {
        ParamError::new(self.origin, self.key(key), message)
    }

    fn get(&mut self, key: &'static str) -> Option<&'a toml::Value> {
        self.known.push(key);
        self.table.get(key)
    }

    /// Marks `key` as known without reading it (one of two alternatives).
    pub fn allow(&mut self, key: &'static str) {
        self.known.push(key);
    }

    /// The raw value of `key`, marked as known.
    pub fn raw(&mut self, key: &'static str) -> Option<&'a toml::Value> {
        self.get(key)
    }

    pub fn has(&self, key: &str) -> bool {
        self.table.contains_key(key)
    }

    /// A sub-table; an absent one reads as empty, so that every key in it takes its default.
    pub fn section(&mut self, key: &'static str) -> Result<Section<'a>, ParamError> {
        static EMPTY: std::sync::OnceLock<toml::Table> = std::sync::OnceLock::new();
        let path = self.key(key);
        let table = match self.get(key) {
            None => EMPTY.get_or_init(toml::Table::new),
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(self.err(key, "must be a table, written `[section]`")),
        };
        Ok(Section { origin: self.origin, path, table, known: Vec::new() })
    }

    pub fn f64(&mut self, key: &'static str, bounds: Bounds, default: Option<f64>) -> Result<f64, ParamError> {
        let x = match self.get(key) {
            None => default.ok_or_else(|| self.err(key, format!("is missing; give a number in {bounds}")))?,
            Some(v) => as_number(v).ok_or_else(|| self.err(key, format!("must be a number in {bounds}")))?,
        };
        bounds.check(self.origin, &self.key(key), x)
    }

    pub fn rgb(
        &mut self,
        key: &'static str,
        bounds: Bounds,
        default: Option<[f64; 3]>,
    ) -> Result<[f64; 3], ParamError> {
        let hint = || format!("must be a number or a list of 3 numbers, each in {bounds}");
        let rgb = match self.get(key) {
            None => default.ok_or_else(|| self.err(key, format!("is missing; it {}", hint())))?,
            Some(toml::Value::Array(a)) if a.len() == 3 => {
                let mut rgb = [0.0; 3];
                for (c, v) in rgb.iter_mut().zip(a) {
                    *c = as_number(v).ok_or_else(|| self.err(key, hint()))?;
                }
                rgb
            }
            Some(v) => [as_number(v).ok_or_else(|| self.err(key, hint()))?; 3],
        };
        for c in rgb {
            bounds.check(self.origin, &self.key(key), c)?;
        }
        Ok(rgb)
    }

    pub fn string(&mut self, key: &'static str) -> Result<Option<String>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(toml::Value::String(s)) => Ok(Some(s.clone())),
            Some(_) => Err(self.err(key, "must be a string in quotes")),
        }
    }

    /// A list of strings, or one string standing for a list of one.
    pub fn strings(&mut self, key: &'static str) -> Result<Vec<String>, ParamError> {
        match self.get(key) {
            None => Ok(Vec::new()),
            Some(toml::Value::String(s)) => Ok(vec![s.clone()]),
            Some(toml::Value::Array(a)) => a
                .iter()
                .map(|v| v.as_str().map(str::to_string).ok_or_else(|| self.err(key, "must be a list of strings")))
                .collect(),
            Some(_) => Err(self.err(key, "must be a string or a list of strings")),
        }
    }

    pub fn bool(&mut self, key: &'static str) -> Result<Option<bool>, ParamError> {
        match self.get(key) {
            None => Ok(None),
            Some(toml::Value::Boolean(b)) => Ok(Some(*b)),
            Some(_) => Err(self.err(key, "must be true or false")),
        }
    }

    /// Fails on the first key that no reader asked for, suggesting the nearest known one.
    pub fn finish(self) -> Result<(), ParamError> {
        let mut keys: Vec<&String> = self.table.keys().collect();
        keys.sort();
        for key in keys {
            if !self.known.contains(&key.as_str()) {
                let hint = match nearest(key, &self.known) {
                    Some(k) => format!("unknown key; did you mean `{}`?", self.key(k)),
                    None => format!("unknown key; known keys here are: {}", self.known.join(", ")),
                };
                return Err(self.err(key, hint));
            }
        }
        Ok(())
    }
}

fn as_number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// The known key closest to `key` in edit distance, if it is close enough to be a typo.
pub fn nearest<'k>(key: &str, known: &[&'k str]) -> Option<&'k str> {
    known.iter().map(|k| (edit_distance(key, k), *k)).filter(|(d, k)| *d <= 2 + k.len() / 4).min().map(|(_, k)| k)
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != *cb)).min(row[j] + 1).min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// Parses TOML text, naming the file and line of a syntax error.
pub fn parse_toml(origin: &str, text: &str) -> Result<toml::Table, ParamError> {
    text.parse::<toml::Table>().map_err(|e| {
        let line = e.span().map(|s| text[..s.start].lines().count().max(1));
        let msg = e.message().to_lowercase().replace('\n', "; ");
        match line {
            Some(l) => ParamError::new(origin, "", format!("line {l}: {msg}; fix the toml syntax")),
            None => ParamError::new(origin, "", format!("{msg}; fix the toml syntax")),
        }
    })
}

/// `name()`, `NAMES` and `FromStr` for an enum of named choices (a flag's or a scene key's
/// values); the error lists the choices.
macro_rules! named_choices {
    ($ty:ty { $($variant:ident = $name:literal),* $(,)? }) => {
        impl $ty {
            /// Every choice, as written in flags and scene files.
            pub const NAMES: &'static [&'static str] = &[$($name),*];

            pub fn name(self) -> &'static str {
                match self { $(Self::$variant => $name,)* }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;

            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($name => Ok(Self::$variant),)*
                    _ => Err(format!("`{s}` is not one of: {}", Self::NAMES.join(", "))),
                }
            }
        }
    };
}
pub(crate) use named_choices;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_suggests_nearest() {
        let t = parse_toml("p.toml", "diameter_umm = 3\n").unwrap();
        let mut s = Section::root("p.toml", &t);
        let _ = s.f64("diameter_um", Bounds::positive(10.0), Some(1.0)).unwrap();
        let e = s.finish().unwrap_err();
        assert_eq!(e.key, "diameter_umm");
        assert!(e.message.contains("did you mean `diameter_um`"), "{e}");
    }

    #[test]
    fn range_error_names_key_and_range() {
        let t = parse_toml("p.toml", "[binder]\nior = -1\n").unwrap();
        let mut s = Section::root("p.toml", &t);
        let mut b = s.section("binder").unwrap();
        let e = b.f64("ior", Bounds::positive(10.0), None).unwrap_err();
        assert_eq!(e.to_string(), "p.toml: key `binder.ior`: -1 is out of range; use a value in (0, 10]");
    }

    #[test]
    fn nan_is_out_of_every_range() {
        assert!(!Bounds::closed(f64::NEG_INFINITY, f64::INFINITY).contains(f64::NAN));
        let t = parse_toml("p.toml", "x = nan\n").unwrap();
        let mut s = Section::root("p.toml", &t);
        assert!(s.f64("x", Bounds::closed(-1.0, 1.0), None).is_err());
    }

    #[test]
    fn syntax_error_names_line() {
        let e = parse_toml("p.toml", "a = 1\nb = = 2\n").unwrap_err();
        assert!(e.message.starts_with("line 2:"), "{e}");
    }
}
