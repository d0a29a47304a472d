//! The contract's JSON forms: round trips of the documented shapes and the component schemas.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use zeroscene_api::edits::{EditResult, InstanceOp, ObjectPatch};
use zeroscene_api::events::{EditEvent, JobEvent, StatusEvent};
use zeroscene_api::{EditKind, JobStatus, Stage};

#[test]
fn events_are_tagged_by_type() {
    let e = JobEvent::Status(StatusEvent::failed("boom", "internal"));
    let v = serde_json::to_value(&e).unwrap();
    assert_eq!(v, serde_json::json!({"type": "status", "status": "failed", "error": "boom", "code": "internal"}));
    let p: JobEvent = serde_json::from_str(
        r#"{"type":"progress","stage":"point_cloud","fraction":0.5,"message":"m","implementation":null}"#,
    )
    .unwrap();
    assert!(matches!(p, JobEvent::Progress(ref p) if p.stage == Stage::PointCloud));
    let edit = JobEvent::Edit(EditEvent {
        edit: "e".into(),
        kind: EditKind::AddInstance,
        status: JobStatus::Running,
        stage: "instances".into(),
        fraction: 0.1,
        message: String::new(),
        implementation: None,
        file: None,
    });
    let v = serde_json::to_value(&edit).unwrap();
    assert_eq!(v["type"], "edit");
    assert_eq!(v["kind"], "add_instance");
    assert!(v.get("file").is_some_and(serde_json::Value::is_null), "every edit field is present: {v}");
    assert_eq!(serde_json::from_value::<JobEvent>(v).unwrap(), edit);
}

#[test]
fn requests_parse_as_documented() {
    let op: InstanceOp = serde_json::from_str(r#"{"op":"add","box":[1,2,30,40]}"#).unwrap();
    assert_eq!(op, InstanceOp::Add { bbox: [1.0, 2.0, 30.0, 40.0] });
    assert!(
        serde_json::from_str::<InstanceOp>(r#"{"op":"add","box":[1,2,30,40],"x":1}"#).is_err(),
        "unknown fields are refused"
    );
    let patch: ObjectPatch = serde_json::from_str(r#"{"name":"mug"}"#).unwrap();
    assert_eq!(patch.name.as_deref(), Some("mug"));
    assert!(serde_json::from_str::<ObjectPatch>(r#"{"nam":"mug"}"#).is_err());
    let objects: EditResult = serde_json::from_str(r#"{"objects":["object-1"]}"#).unwrap();
    assert!(objects.texture().is_none());
}

#[test]
fn names_match_their_serde_form() {
    for s in Stage::ALL {
        assert_eq!(serde_json::to_value(s).unwrap(), s.name());
        assert_eq!(Stage::parse(s.name()), Some(s));
    }
    for k in EditKind::ALL {
        assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
    }
    for j in JobStatus::ALL {
        assert_eq!(serde_json::to_value(j).unwrap(), j.as_str());
    }
}

#[test]
fn components_cover_the_contract_and_refer_inside_it() {
    let c = zeroscene_api::schema::components();
    for name in [
        "Error",
        "Health",
        "SceneStatus",
        "SceneDocument",
        "Progress",
        "JobEvent",
        "EditRecord",
        "EditResult",
        "TextureResult",
        "Queued",
        "InstanceOp",
        "ObjectPatch",
        "TextureParams",
        "Stage",
        "JobStatus",
    ] {
        assert!(c.contains_key(name), "component {name} missing; have {:?}", c.keys().collect::<Vec<_>>());
    }
    let text = serde_json::to_string(&c).unwrap();
    for r in text.split("\"$ref\":\"").skip(1) {
        let target = r.split('"').next().unwrap();
        let name = target
            .strip_prefix("#/components/schemas/")
            .unwrap_or_else(|| panic!("reference outside the components: {target}"));
        assert!(c.contains_key(name), "dangling reference {target}");
    }
}
