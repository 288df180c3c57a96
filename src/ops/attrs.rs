//! Attribute access for op builders: typed getters with defaults, and a final check that
//! rejects attributes the op never asked for.

use crate::error::{Error, Result};
use serde_json::{Map, Value};
use std::cell::RefCell;
use std::collections::HashSet;

pub struct Attrs<'a> {
    node: &'a str,
    map: &'a Map<String, Value>,
    used: RefCell<HashSet<&'a str>>,
}

impl<'a> Attrs<'a> {
    pub fn new(node: &'a str, map: &'a Map<String, Value>) -> Self {
        Attrs {
            node,
            map,
            used: RefCell::new(HashSet::new()),
        }
    }

    fn get(&self, key: &'static str) -> Option<&'a Value> {
        self.used.borrow_mut().insert(key);
        self.map.get(key)
    }

    fn bad(&self, key: &str, want: &str, v: &Value) -> Error {
        Error::graph(
            self.node,
            format!("attribute '{key}' must be {want}, got {v}"),
        )
    }

    /// The attribute's JSON value as written (marked as read), for structured attributes.
    pub fn raw(&self, key: &'static str) -> Option<&'a Value> {
        self.get(key)
    }

    pub fn has(&self, key: &'static str) -> bool {
        self.get(key).is_some()
    }

    pub fn usize(&self, key: &'static str, default: usize) -> Result<usize> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_u64()
                .map(|x| x as usize)
                .ok_or_else(|| self.bad(key, "a non-negative integer", v)),
        }
    }

    pub fn f32(&self, key: &'static str, default: f32) -> Result<f32> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_f64()
                .map(|x| x as f32)
                .ok_or_else(|| self.bad(key, "a number", v)),
        }
    }

    pub fn bool(&self, key: &'static str, default: bool) -> Result<bool> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v.as_bool().ok_or_else(|| self.bad(key, "true or false", v)),
        }
    }

    /// A string from `allowed`.
    pub fn choice(
        &self,
        key: &'static str,
        allowed: &[&'static str],
        default: &'static str,
    ) -> Result<&'static str> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_str()
                .and_then(|s| allowed.iter().find(|a| **a == s).copied())
                .ok_or_else(|| self.bad(key, &format!("one of {allowed:?}"), v)),
        }
    }

    /// A list of `n` non-negative integers; a single integer is accepted for all of them.
    pub fn usizes(&self, key: &'static str, n: usize, default: &[usize]) -> Result<Vec<usize>> {
        match self.get(key) {
            None => Ok(default.to_vec()),
            Some(Value::Number(x)) if x.as_u64().is_some() => {
                Ok(vec![x.as_u64().unwrap_or(0) as usize; n])
            }
            Some(v @ Value::Array(a)) if a.len() == n => a
                .iter()
                .map(|x| {
                    x.as_u64()
                        .map(|x| x as usize)
                        .ok_or_else(|| self.bad(key, &format!("{n} non-negative integers"), v))
                })
                .collect(),
            Some(v) => Err(self.bad(key, &format!("{n} non-negative integers"), v)),
        }
    }

    /// An integer (negative allowed).
    pub fn i64(&self, key: &'static str, default: i64) -> Result<i64> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v.as_i64().ok_or_else(|| self.bad(key, "an integer", v)),
        }
    }

    /// A number, or `None` when the attribute is absent.
    pub fn opt_f32(&self, key: &'static str) -> Result<Option<f32>> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => v
                .as_f64()
                .map(|x| Some(x as f32))
                .ok_or_else(|| self.bad(key, "a number", v)),
        }
    }

    /// A list of integers (negative allowed). With `n`, exactly `n` of them, a single integer
    /// standing for all; without, any length (a single integer is a list of one).
    pub fn i64s(&self, key: &'static str, n: Option<usize>, default: &[i64]) -> Result<Vec<i64>> {
        let want = match n {
            Some(n) => format!("{n} integers"),
            None => "a list of integers".to_string(),
        };
        match self.get(key) {
            None => Ok(default.to_vec()),
            Some(Value::Number(x)) if x.as_i64().is_some() => {
                Ok(vec![x.as_i64().unwrap_or(0); n.unwrap_or(1)])
            }
            Some(v @ Value::Array(a)) if n.is_none_or(|n| a.len() == n) => a
                .iter()
                .map(|x| x.as_i64().ok_or_else(|| self.bad(key, &want, v)))
                .collect(),
            Some(v) => Err(self.bad(key, &want, v)),
        }
    }

    /// A list of `n` numbers; a single number is accepted for all of them.
    pub fn f64s(&self, key: &'static str, n: usize, default: &[f64]) -> Result<Vec<f64>> {
        let want = format!("{n} numbers");
        match self.get(key) {
            None => Ok(default.to_vec()),
            Some(Value::Number(x)) if x.as_f64().is_some() => {
                Ok(vec![x.as_f64().unwrap_or(0.0); n])
            }
            Some(v @ Value::Array(a)) if a.len() == n => a
                .iter()
                .map(|x| x.as_f64().ok_or_else(|| self.bad(key, &want, v)))
                .collect(),
            Some(v) => Err(self.bad(key, &want, v)),
        }
    }

    /// A 2-element `[h, w]` attribute whose entries must be at least `min`.
    pub fn pair(&self, key: &'static str, default: usize, min: usize) -> Result<[usize; 2]> {
        let v = self.usizes(key, 2, &[default, default])?;
        if v[0] < min || v[1] < min {
            return Err(Error::graph(
                self.node,
                format!("attribute '{key}' must be at least {min}, got {v:?}"),
            ));
        }
        Ok([v[0], v[1]])
    }

    /// Fails if the node has attributes nothing asked for.
    pub fn finish(self, op: &str) -> Result<()> {
        let used = self.used.borrow();
        let mut unknown: Vec<&String> = self
            .map
            .keys()
            .filter(|k| !used.contains(k.as_str()))
            .collect();
        unknown.sort();
        match unknown.first() {
            None => Ok(()),
            Some(k) => Err(Error::graph(
                self.node,
                format!("{op}: unknown attribute '{k}' (known: {:?})", {
                    let mut u: Vec<&&str> = used.iter().collect();
                    u.sort();
                    u
                }),
            )),
        }
    }
}
