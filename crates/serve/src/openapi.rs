//! The checked-in OpenAPI description (`openapi.json`) and a small validator of JSON
//! values against its schemas (types, required and unknown properties, `$ref`s within
//! the document), so that tests can keep the description true to the service.

use serde_json::Value;

/// The OpenAPI document of the service.
pub const SPEC: &str = include_str!("../openapi.json");

/// The parsed document.
pub fn spec() -> Value {
    serde_json::from_str(SPEC).expect("openapi.json is valid JSON")
}

fn resolve<'a>(doc: &'a Value, schema: &'a Value) -> &'a Value {
    match schema.get("$ref").and_then(Value::as_str) {
        Some(r) => {
            let mut cur = doc;
            for part in r.trim_start_matches("#/").split('/') {
                cur = &cur[part];
            }
            resolve(doc, cur)
        }
        None => schema,
    }
}

/// Checks `value` against `schema` (resolved within `doc`); the error names the path.
pub fn validate(doc: &Value, schema: &Value, value: &Value, path: &str) -> Result<(), String> {
    if value.is_null() && schema.get("nullable").and_then(Value::as_bool) == Some(true) {
        return Ok(());
    }
    let schema = resolve(doc, schema);
    let ty = schema.get("type").and_then(Value::as_str).unwrap_or("any");
    let ok = match ty {
        "object" => value.is_object(),
        "array" => value.is_array(),
        "string" => value.is_string(),
        "number" => value.is_number(),
        "integer" => value.is_u64() || value.is_i64(),
        "boolean" => value.is_boolean(),
        _ => true,
    };
    if !ok {
        return Err(format!("{path}: expected {ty}, found {value}"));
    }
    if let (Some(props), Some(obj)) = (schema.get("properties").and_then(Value::as_object), value.as_object())
    {
        for req in schema.get("required").and_then(Value::as_array).into_iter().flatten() {
            let k = req.as_str().unwrap_or("");
            if !obj.contains_key(k) {
                return Err(format!("{path}: required property `{k}` is missing"));
            }
        }
        for (k, v) in obj {
            let sub =
                props.get(k).ok_or_else(|| format!("{path}: property `{k}` is not in the description"))?;
            validate(doc, sub, v, &format!("{path}.{k}"))?;
        }
    }
    if let (Some(items), Some(arr)) = (schema.get("items"), value.as_array()) {
        for (i, v) in arr.iter().enumerate() {
            validate(doc, items, v, &format!("{path}[{i}]"))?;
        }
    }
    Ok(())
}

/// The schema of a response (`status` as in the document, e.g. "200") of `method path`.
pub fn response_schema(doc: &Value, method: &str, path: &str, status: &str) -> Option<Value> {
    doc["paths"][path][method]["responses"][status]["content"]["application/json"]["schema"]
        .as_object()
        .map(|o| Value::Object(o.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ApiError, GraspRequest, GraspResponse, Health, ImageSize, Timing, ROUTES};
    use gtpcl_grasp::camera::{GraspPose, Intrinsics};
    use gtpcl_grasp::frames::{CameraPose, PositionQuaternion};
    use gtpcl_infer::request::{Crop, DetectedGrasp};

    #[test]
    fn the_description_lists_exactly_the_routes() {
        let doc = spec();
        let mut described: Vec<(String, String)> = Vec::new();
        for (p, item) in doc["paths"].as_object().unwrap() {
            for m in item.as_object().unwrap().keys() {
                described.push((m.clone(), p.clone()));
            }
        }
        described.sort();
        let mut routes: Vec<(String, String)> =
            ROUTES.iter().map(|(m, p)| (m.to_string(), p.to_string())).collect();
        routes.sort();
        assert_eq!(described, routes);
    }

    #[test]
    fn the_schemas_match_the_types() {
        let doc = spec();
        let req = GraspRequest {
            rgb: Some("iVBO".into()),
            depth: Some("SUkq".into()),
            depth_scale: Some(0.001),
            intrinsics: Some(Intrinsics { fx: 600.0, fy: 600.0, cx: 320.0, cy: 240.0 }),
            grasps: Some(3),
            crop: Some(Crop { x: 0, y: 0, width: 64, height: 64 }),
            extrinsics: Some(CameraPose::PositionQuaternion(PositionQuaternion {
                position: [0.4, 0.0, 0.9],
                quaternion: [1.0, 0.0, 0.0, 0.0],
            })),
            approach_distance: Some(0.1),
            max_opening_mm: Some(85.0),
            maps: true,
        };
        let schema =
            &doc["paths"]["/v1/grasps"]["post"]["requestBody"]["content"]["application/json"]["schema"];
        validate(&doc, schema, &serde_json::to_value(&req).unwrap(), "request").unwrap();
        // Every property the description allows is a field of the request type.
        let example =
            &doc["paths"]["/v1/grasps"]["post"]["requestBody"]["content"]["application/json"]["example"];
        let _: GraspRequest = serde_json::from_value(example.clone()).unwrap();
        let props = resolve(&doc, schema)["properties"].as_object().unwrap();
        let fields = serde_json::to_value(&req).unwrap();
        assert_eq!(props.keys().collect::<Vec<_>>(), fields.as_object().unwrap().keys().collect::<Vec<_>>());

        let pose = GraspPose {
            position: [0.0, 0.0, 0.5],
            orientation: [0.0, 0.0, 0.0, 1.0],
            width_m: 0.03,
            jaw_m: 0.01,
        };
        let resp = GraspResponse {
            grasps: vec![DetectedGrasp {
                grasp: gtpcl_grasp::Grasp {
                    quality: 0.9,
                    ..gtpcl_grasp::Grasp::new(1.0, 2.0, 0.1, 30.0, 15.0)
                },
                pose: Some(pose),
                approach: Some(pose),
                base_pose: Some(pose),
                base_approach: None,
            }],
            image: ImageSize { width: 640, height: 480 },
            window: Some(gtpcl_data::Window { left_px: 208.0, top_px: 128.0, side_px: 224.0 }),
            timing_ms: Timing { queue: 0.1, inference: 20.0 },
            maps: Some(
                [("quality", "iVBO"), ("angle", "iVBO"), ("opening", "iVBO")]
                    .map(|(k, v)| (k.into(), v.into()))
                    .into(),
            ),
        };
        let ok = response_schema(&doc, "post", "/v1/grasps", "200").unwrap();
        validate(&doc, &ok, &serde_json::to_value(&resp).unwrap(), "response").unwrap();
        let h = Health { status: "ok".into(), in_flight: 0, served: 1, rss_bytes: Some(1) };
        validate(
            &doc,
            &response_schema(&doc, "get", "/healthz", "200").unwrap(),
            &serde_json::to_value(&h).unwrap(),
            "health",
        )
        .unwrap();
        let e = ApiError { error: "x".into(), field: Some("rgb".into()), status: 422 };
        validate(
            &doc,
            &response_schema(&doc, "post", "/v1/grasps", "422").unwrap(),
            &serde_json::to_value(&e).unwrap(),
            "error",
        )
        .unwrap();
        // The validator itself rejects unknown and missing properties.
        let bad = serde_json::json!({"grasps": [], "image": {"width": 1, "height": 1}, "timing_ms": {"queue": 0, "inference": 0}, "extra": 1});
        assert!(validate(&doc, &ok, &bad, "r").unwrap_err().contains("extra"));
        let missing = serde_json::json!({"grasps": []});
        assert!(validate(&doc, &ok, &missing, "r").unwrap_err().contains("image"));
    }
}
