//! A checker for the subset of JSON Schema (draft 2020-12) that `crates/robot/schema/*.json` use,
//! for the tests: `type`, `const`, `enum`, `required`, `properties`, `additionalProperties`,
//! `items`, `minimum`, `maximum`, `minLength` and local `$ref`s to `#/$defs/...`. A keyword
//! outside the subset is an error, so a schema never says more than the tests check.
//!
//! `strict` also refuses payload fields a schema does not describe: the published schemas
//! stay open (consumers ignore unknown fields, so a new field keeps the major version), but
//! the bridge never sends an undocumented one. Used by the bridge's unit tests and by
//! `tests/tests/bridge.rs` (the `schema-check` feature), with serde_json only.

use serde_json::Value;

const ANNOTATIONS: &[&str] = &[
    "$schema",
    "$id",
    "$comment",
    "title",
    "description",
    "$defs",
];

/// The schema file of a payload kind (`classification`, `action`, `next`, `status`).
pub fn load(dir: &std::path::Path, kind: &str) -> Value {
    let path = dir.join(format!("{kind}.schema.json"));
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Checks `value` against `schema`; returns every violation with its JSON path.
pub fn check(schema: &Value, value: &Value, strict: bool) -> Vec<String> {
    let mut errors = Vec::new();
    at(schema, schema, value, "$", strict, &mut errors);
    errors
}

fn type_matches(name: &str, v: &Value) -> bool {
    match name {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "integer" => v.is_i64() || v.is_u64(),
        "number" => v.is_number(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        other => panic!("unknown JSON Schema type '{other}'"),
    }
}

fn at(root: &Value, schema: &Value, v: &Value, path: &str, strict: bool, errors: &mut Vec<String>) {
    let Some(s) = schema.as_object() else {
        match schema {
            Value::Bool(true) => return,
            Value::Bool(false) => {
                errors.push(format!("{path}: not allowed"));
                return;
            }
            _ => panic!("{path}: a schema is an object or a boolean, not {schema}"),
        }
    };
    for (key, rule) in s {
        match key.as_str() {
            k if ANNOTATIONS.contains(&k) => {}
            "$ref" => {
                let r = rule.as_str().unwrap();
                let name = r
                    .strip_prefix("#/$defs/")
                    .unwrap_or_else(|| panic!("{path}: only local #/$defs/ refs, not {r}"));
                let target = &root["$defs"][name];
                assert!(!target.is_null(), "{path}: $ref {r} does not exist");
                at(root, target, v, path, strict, errors);
            }
            "type" => {
                let ok = match rule {
                    Value::String(t) => type_matches(t, v),
                    Value::Array(ts) => ts.iter().any(|t| type_matches(t.as_str().unwrap(), v)),
                    _ => panic!("{path}: bad type {rule}"),
                };
                if !ok {
                    errors.push(format!("{path}: {v} is not of type {rule}"));
                }
            }
            "const" => {
                if v != rule {
                    errors.push(format!("{path}: {v} is not {rule}"));
                }
            }
            "enum" => {
                if !rule.as_array().unwrap().contains(v) {
                    errors.push(format!("{path}: {v} is not one of {rule}"));
                }
            }
            "minimum" | "maximum" => {
                if let (Some(x), Some(limit)) = (v.as_f64(), rule.as_f64()) {
                    let bad = if key == "minimum" {
                        x < limit
                    } else {
                        x > limit
                    };
                    if bad {
                        errors.push(format!("{path}: {v} is beyond the {key} {rule}"));
                    }
                }
            }
            "minLength" => {
                if let Some(t) = v.as_str()
                    && (t.chars().count() as u64) < rule.as_u64().unwrap()
                {
                    errors.push(format!("{path}: '{t}' is shorter than {rule}"));
                }
            }
            "required" => {
                if let Some(o) = v.as_object() {
                    for r in rule.as_array().unwrap() {
                        if !o.contains_key(r.as_str().unwrap()) {
                            errors.push(format!("{path}: required field {r} is missing"));
                        }
                    }
                }
            }
            "properties" => {
                if let Some(o) = v.as_object() {
                    for (name, sub) in rule.as_object().unwrap() {
                        if let Some(x) = o.get(name) {
                            at(root, sub, x, &format!("{path}.{name}"), strict, errors);
                        }
                    }
                }
            }
            "additionalProperties" => {}
            "items" => {
                if let Some(a) = v.as_array() {
                    for (i, x) in a.iter().enumerate() {
                        at(root, rule, x, &format!("{path}[{i}]"), strict, errors);
                    }
                }
            }
            other => panic!("{path}: JSON Schema keyword '{other}' is outside the checked subset"),
        }
    }
    // Fields the schema does not name: allowed by `additionalProperties` (a schema or true,
    // the default), refused when it is false or, in strict mode, when there is none.
    if let Some(o) = v.as_object() {
        let named = s.get("properties").and_then(Value::as_object);
        for (name, x) in o {
            if named.is_some_and(|p| p.contains_key(name)) {
                continue;
            }
            match s.get("additionalProperties") {
                Some(extra @ Value::Object(_)) => {
                    at(root, extra, x, &format!("{path}.{name}"), strict, errors)
                }
                Some(Value::Bool(false)) => {
                    errors.push(format!("{path}: field '{name}' is not allowed"))
                }
                Some(_) => {}
                None if strict && (named.is_some() || s.contains_key("required")) => errors.push(
                    format!("{path}: field '{name}' is not described in the schema"),
                ),
                None => {}
            }
        }
    }
}
