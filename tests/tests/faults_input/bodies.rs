//! The proptest strategies of broken bodies: wrong types, out-of-range numbers, bad enum
//! values, missing and unknown fields, broken and non-object JSON, deep nesting.

use proptest::prelude::*;
use proptest::strategy::Union;
use serde_json::{Value, json};

use super::endpoints::{Endpoint, Field, Kind};

fn json_scalar() -> BoxedStrategy<Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|v| json!(v)),
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| json!(v)),
        "\\PC{0,24}".prop_map(Value::String),
    ]
    .boxed()
}

fn json_value() -> BoxedStrategy<Value> {
    json_scalar()
        .prop_recursive(3, 16, 4, |inner| {
            prop_oneof![
                proptest::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
                proptest::collection::btree_map("[a-z_]{1,8}", inner, 0..4)
                    .prop_map(|m| Value::Object(m.into_iter().collect())),
            ]
        })
        .boxed()
}

/// A value of the wrong JSON type for `field`.
fn wrong_type(field: Field) -> BoxedStrategy<Value> {
    let is_text = matches!(field.kind, Kind::Enum(_) | Kind::Text);
    let mut options: Vec<BoxedStrategy<Value>> = vec![Just(json!({"x": 1})).boxed()];
    if !is_text {
        options.push("[a-z]{0,6}".prop_map(Value::String).boxed());
    }
    if !field.nullable {
        options.push(Just(Value::Null).boxed());
    }
    let fixed: &[Value] = &match field.kind {
        // A numeric string is still a string.
        Kind::Num { .. } | Kind::AnyNum => vec![json!(true), json!([1.0]), json!("12")],
        Kind::Bool => vec![json!(1), json!("true"), json!([true])],
        Kind::Enum(_) | Kind::Text => vec![json!(7), json!(["positive"]), json!(false)],
        Kind::Vec2 => vec![
            json!(0.1),
            json!([0.1]),
            json!([0.1, 0.2, 0.3]),
            json!(["0.1", "0.2"]),
            json!([[0.1], [0.2]]),
            json!({"x": 0.0, "y": 0.13}),
        ],
        Kind::Mat2 { .. } => vec![
            json!([1.0, 0.0, 0.0, 1.0]),
            json!([[1.0, 0.0]]),
            json!([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
            json!([["1", 0.0], [0.0, 1.0]]),
            json!(300.0),
        ],
        Kind::TextList => vec![json!([1, 2]), json!([["a"]]), json!(5)],
        Kind::IntList => vec![json!([-1]), json!([0.5]), json!(["0"]), json!(3)],
    };
    options.extend(fixed.iter().cloned().map(|v| Just(v).boxed()));
    Union::new(options).boxed()
}

/// A number of the right type outside the documented range, if the field has one.
fn out_of_range(kind: Kind) -> Option<BoxedStrategy<Value>> {
    match kind {
        Kind::Num {
            lo,
            lo_closed,
            hi,
            hi_closed,
            int,
        } => {
            let mut options: Vec<BoxedStrategy<Value>> = Vec::new();
            let below = (1.0f64..1e6).prop_map(move |d| lo - d);
            if int {
                options.push(
                    below
                        .prop_map(|v| v.floor())
                        .prop_filter("integral", |v| v.is_finite())
                        .prop_map(|v| json!(v as i64))
                        .boxed(),
                );
                // A fraction where an integer is needed.
                options.push(Just(json!(lo + 0.5)).boxed());
            } else {
                options.push(below.prop_map(|v| json!(v)).boxed());
            }
            if !lo_closed {
                options.push(Just(json!(lo)).boxed());
                if lo == 0.0 {
                    options.push(Just(json!(-0.0)).boxed());
                }
            }
            if hi.is_finite() {
                if int {
                    options.push(
                        (1u64..1_000_000)
                            .prop_map(move |d| json!(hi as u64 + d))
                            .boxed(),
                    );
                } else {
                    options.push((1e-6f64..1e6).prop_map(move |d| json!(hi + d)).boxed());
                    options.push(Just(json!(1e300)).boxed());
                }
                if !hi_closed {
                    options.push(Just(json!(hi)).boxed());
                }
            }
            Some(Union::new(options).boxed())
        }
        Kind::Mat2 { max_eig } => Some(
            prop_oneof![
                // Indefinite, negative definite, zero, too stiff.
                Just(json!([[1.0, 2.0], [2.0, 1.0]])),
                Just(json!([[-1.0, 0.0], [0.0, -1.0]])),
                Just(json!([[0.0, 0.0], [0.0, 0.0]])),
                Just(json!([[max_eig * 1.5, 0.0], [0.0, 1.0]])),
                Just(json!([[1e300, 0.0], [0.0, 1e300]])),
            ]
            .boxed(),
        ),
        _ => None,
    }
}

fn bad_enum(kind: Kind) -> Option<BoxedStrategy<Value>> {
    match kind {
        Kind::Enum(valid) => Some(
            prop_oneof![
                "[a-z_]{0,16}",
                Just("Positive".to_owned()),
                Just("FREE_CONTROL".to_owned()),
                Just(" free_control".to_owned()),
                "\\PC{1,8}",
            ]
            .prop_filter("not a valid value", move |s| !valid.contains(&s.as_str()))
            .prop_map(Value::String)
            .boxed(),
        ),
        _ => None,
    }
}

fn with(valid: &Value, name: &str, v: Value) -> Value {
    let mut b = valid.clone();
    b[name] = v;
    b
}

/// `valid` with field `name` replaced by a value of `values`, described as "`name` `what`".
fn replaced(
    valid: &Value,
    name: &'static str,
    what: &'static str,
    values: BoxedStrategy<Value>,
) -> BoxedStrategy<(String, Vec<u8>)> {
    let valid = valid.clone();
    values
        .prop_map(move |v| {
            (
                format!("{name} {what}"),
                with(&valid, name, v).to_string().into_bytes(),
            )
        })
        .boxed()
}

/// One broken body for `ep`, with a description.
pub(super) fn broken_body(ep: &Endpoint) -> BoxedStrategy<(String, Vec<u8>)> {
    let mut options: Vec<BoxedStrategy<(String, Vec<u8>)>> = Vec::new();
    let valid = ep.valid.clone();
    let names: Vec<&'static str> = ep.fields.iter().map(|f| f.name).collect();
    {
        let valid = valid.clone();
        options.push(
            ("[a-z_]{1,12}", json_value())
                .prop_filter("unknown name", move |(n, _)| !names.contains(&n.as_str()))
                .prop_map(move |(n, v)| {
                    (
                        format!("unknown field {n}"),
                        with(&valid, &n, v).to_string().into_bytes(),
                    )
                })
                .boxed(),
        );
    }
    for field in &ep.fields {
        let fld = *field;
        options.push(replaced(
            &valid,
            fld.name,
            "of the wrong type",
            wrong_type(fld),
        ));
        if let Some(s) = out_of_range(fld.kind) {
            options.push(replaced(&valid, fld.name, "out of range", s));
        }
        if let Some(s) = bad_enum(fld.kind) {
            options.push(replaced(&valid, fld.name, "not a valid value", s));
        }
        if fld.required {
            let mut b = valid.clone();
            b.as_object_mut().unwrap().remove(fld.name);
            options
                .push(Just((format!("{} missing", fld.name), b.to_string().into_bytes())).boxed());
        }
    }
    let text = valid.to_string().into_bytes();
    let n = text.len();
    {
        let t = text.clone();
        options.push(
            (0..n)
                .prop_map(move |cut| ("truncated JSON".to_owned(), t[..cut].to_vec()))
                .boxed(),
        );
    }
    {
        let t = text.clone();
        options.push(
            proptest::collection::vec(any::<u8>(), 1..8)
                .prop_map(move |junk| {
                    let mut b = t.clone();
                    b.extend(junk);
                    ("trailing garbage".to_owned(), b)
                })
                .prop_filter("still invalid", |(_, b)| {
                    serde_json::from_slice::<Value>(b).is_err()
                })
                .boxed(),
        );
    }
    options.push(
        proptest::collection::vec(any::<u8>(), 1..200)
            .prop_filter("not JSON", |b| serde_json::from_slice::<Value>(b).is_err())
            .prop_map(|b| ("random bytes".to_owned(), b))
            .boxed(),
    );
    options.push(
        prop_oneof![
            Just(json!([])),
            Just(json!(null)),
            Just(json!(42)),
            Just(json!("free_control")),
            Just(json!(true)),
            json_scalar(),
        ]
        .prop_map(|v| ("not an object".to_owned(), v.to_string().into_bytes()))
        .boxed(),
    );
    options.push(
        (200usize..20_000)
            .prop_map(|depth| {
                let mut b = vec![b'['; depth];
                b.extend(vec![b']'; depth]);
                (format!("nested {depth} deep"), b)
            })
            .boxed(),
    );
    let text = valid.to_string();
    if text.contains(|c: char| c.is_ascii_digit()) {
        options.push(
            Just((
                "number overflowing f64".to_owned(),
                text.replacen(|c: char| c.is_ascii_digit(), "1e999", 1)
                    .into_bytes(),
            ))
            .boxed(),
        );
    }
    Union::new(options).boxed()
}
