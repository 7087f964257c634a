//! Checkpoints: round trips in each dtype, optimiser state, metadata, strict and
//! non-strict loading with every problem reported, atomic writes, malformed files.

use humain_autograd::Var;
use humain_nn::safetensors::{deserialize, serialize};
use humain_nn::*;
use humain_tensor::{DType, Rng, Tensor};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("humain-nn-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small model with parameters and BatchNorm buffers.
struct Net {
    cnn: ResNet,
    head: Mlp,
}

impl Module for Net {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.child("cnn", &self.cnn);
        v.child("head", &self.head);
    }
}

fn net(seed: u64, dtype: DType) -> Net {
    let mut init = Init::new(seed, dtype);
    let cfg = ResNetConfig {
        in_channels: 3,
        stem_channels: 4,
        stem_stride: 2,
        stages: vec![(4, 1, 1), (8, 2, 1)],
        out_dim: Some(6),
    };
    Net {
        cnn: ResNet::new(&cfg, &mut init).unwrap(),
        head: Mlp::new(&[6, 5, 2], Activation::Gelu, &mut init),
    }
}

fn loss(n: &Net, seed: u64) -> Var {
    let x = Var::constant(Rng::new(seed).uniform_tensor(&[2, 3, 8, 8], -1.0, 1.0, DType::F32));
    n.head
        .forward(&n.cnn.forward(&x).unwrap())
        .unwrap()
        .square()
        .unwrap()
        .mean_all()
        .unwrap()
}

fn assert_same(a: &Net, b: &Net, dtype: DType) {
    let (sa, sb) = (a.state_dict(), b.state_dict());
    assert_eq!(sa.len(), sb.len());
    for (k, t) in sa.iter() {
        let u = sb.get(k).unwrap();
        assert_eq!(t.shape(), u.shape(), "{k}");
        assert_eq!(u.dtype(), DType::F32, "{k} keeps the model's dtype");
        let want = if k.ends_with("num_batches_tracked") {
            t.clone()
        } else {
            t.to_dtype(dtype).to_dtype(DType::F32)
        };
        assert_eq!(
            want.to_vec_f64(),
            u.to_vec_f64(),
            "{k} after a {dtype:?} round trip"
        );
    }
}

#[test]
fn round_trip_in_each_dtype_with_buffers_and_metadata() {
    let d = tmpdir("roundtrip");
    let a = net(1, DType::F32);
    loss(&a, 3); // updates running stats and num_batches_tracked
    loss(&a, 4);
    assert_eq!(a.cnn.bn1.num_batches_tracked.value().item().unwrap(), 2.0);
    for dtype in [DType::F32, DType::F16, DType::BF16, DType::F64] {
        let path = d.join(format!("m-{}.safetensors", dtype.name()));
        let mut meta = BTreeMap::new();
        meta.insert(
            "config".to_string(),
            "{\"width\": 6, \"name\": \"tiny \\\"net\\\"\"}".to_string(),
        );
        save_checkpoint(
            &path,
            &a,
            &SaveOptions {
                dtype: Some(dtype),
                metadata: meta.clone(),
                ..Default::default()
            },
        )
        .unwrap();
        let c = Checkpoint::load(&path).unwrap();
        assert_eq!(c.metadata, meta);
        assert_eq!(c.model.get("cnn.conv1.weight").unwrap().dtype(), dtype);
        let b = net(2, DType::F32);
        let r = c.load_into(&b, LoadOptions::default()).unwrap();
        assert_eq!(r, LoadReport::default());
        assert_same(&a, &b, dtype);
    }
    // The file layout: 8-byte length, JSON header padded to 8 bytes, names as PyTorch's.
    let bytes = std::fs::read(d.join("m-F32.safetensors")).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0);
    let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
    assert!(header
        .contains("\"cnn.layer2.0.downsample.1.running_var\":{\"dtype\":\"F32\",\"shape\":[8]"));
    assert!(header.contains("\"cnn.bn1.num_batches_tracked\":{\"dtype\":\"I64\",\"shape\":[]"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn optimizer_state_round_trip_continues_identically() {
    let d = tmpdir("optim");
    let path = d.join("ckpt.safetensors");
    let a = net(1, DType::F32);
    let mut oa = AdamW::new(a.named_parameters(), AdamWConfig::default());
    for s in 0..2 {
        oa.step(&loss(&a, s).backward().unwrap()).unwrap();
    }
    save_checkpoint(
        &path,
        &a,
        &SaveOptions {
            optimizer: Some(&oa),
            ..Default::default()
        },
    )
    .unwrap();
    let b = net(9, DType::F32);
    let mut ob = AdamW::new(
        b.named_parameters(),
        AdamWConfig {
            lr: 0.5,
            ..Default::default()
        },
    );
    let c = Checkpoint::load(&path).unwrap();
    c.load_into(&b, LoadOptions::default()).unwrap();
    c.restore_optimizer(&mut ob).unwrap();
    assert_eq!(ob.lr(), oa.lr());
    oa.step(&loss(&a, 7).backward().unwrap()).unwrap();
    ob.step(&loss(&b, 7).backward().unwrap()).unwrap();
    assert_same(&a, &b, DType::F32);
    // A different optimiser kind is refused; a checkpoint without one says so.
    let mut sgd = Sgd::new(
        b.named_parameters(),
        SgdConfig {
            lr: 0.1,
            momentum: 0.9,
            weight_decay: 0.0,
            nesterov: false,
        },
    );
    assert!(c
        .restore_optimizer(&mut sgd)
        .unwrap_err()
        .to_string()
        .contains("kind"));
    // A state with a moment missing for an updated parameter is refused, by name.
    let mut torn = Checkpoint::load(&path).unwrap();
    let key = torn
        .optimizer_tensors
        .keys()
        .find(|k| k.starts_with("exp_avg_sq."))
        .cloned()
        .unwrap();
    torn.optimizer_tensors.remove(&key);
    let e = torn.restore_optimizer(&mut ob).unwrap_err().to_string();
    assert!(e.contains(&key) && e.contains("missing"), "{e}");
    save_checkpoint(&path, &a, &SaveOptions::default()).unwrap();
    assert!(Checkpoint::load(&path)
        .unwrap()
        .restore_optimizer(&mut ob)
        .is_err());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn load_reports_every_problem_at_once() {
    let a = net(1, DType::F32);
    let mut sd = a.state_dict();
    sd.remove("head.fc2.bias");
    sd.remove("cnn.bn1.running_mean");
    sd.insert("head.fc9.weight", Tensor::zeros(&[1], DType::F32));
    sd.insert("head.fc1.weight", Tensor::zeros(&[5, 7], DType::F32));
    sd.insert("cnn.fc.bias", Tensor::zeros(&[7], DType::F32));
    let b = net(2, DType::F32);
    let before = b.head.fc1_weight_snapshot();
    let e = b
        .load_state_dict(&sd, LoadOptions::default())
        .unwrap_err()
        .to_string();
    for s in [
        "5 problem(s)",
        "head.fc2.bias: missing",
        "cnn.bn1.running_mean: missing",
        "head.fc9.weight: unexpected",
        "head.fc1.weight: shape [5, 7]",
        "cnn.fc.bias: shape [7]",
    ] {
        assert!(e.contains(s), "{s:?} not in {e}");
    }
    // Nothing was assigned.
    assert_eq!(before, b.head.fc1_weight_snapshot());
    // Non-strict: missing and unexpected are reported, shapes still must fit.
    let e = b
        .load_state_dict(
            &sd,
            LoadOptions {
                strict: false,
                exact_dtype: false,
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("2 problem(s)"), "{e}");
    sd.remove("head.fc1.weight");
    sd.remove("cnn.fc.bias");
    let r = b
        .load_state_dict(
            &sd,
            LoadOptions {
                strict: false,
                exact_dtype: false,
            },
        )
        .unwrap();
    assert_eq!(r.unexpected, ["head.fc9.weight"]);
    assert_eq!(r.missing.len(), 4);
    assert!(r.missing.contains(&"head.fc2.bias".to_string()));
    assert_eq!(
        b.get("head.fc2.weight").unwrap().value().to_vec_f64(),
        a.get("head.fc2.weight").unwrap().value().to_vec_f64()
    );
    // exact_dtype refuses a conversion.
    let half = a.state_dict().to_dtype(DType::F16);
    let e = b
        .load_state_dict(
            &half,
            LoadOptions {
                strict: true,
                exact_dtype: true,
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("dtype F16 in the file, F32 in the model"), "{e}");
}

trait Snap {
    fn fc1_weight_snapshot(&self) -> Vec<f64>;
}
impl Snap for Mlp {
    fn fc1_weight_snapshot(&self) -> Vec<f64> {
        self.layers[0].weight.value().to_vec_f64()
    }
}

#[test]
fn writes_are_atomic_and_replace_the_old_file() {
    let d = tmpdir("atomic");
    let path = d.join("m.safetensors");
    let a = net(1, DType::F32);
    save_checkpoint(&path, &a, &SaveOptions::default()).unwrap();
    let b = net(2, DType::F32);
    save_checkpoint(&path, &b, &SaveOptions::default()).unwrap();
    let names: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["m.safetensors"], "no temporary file left behind");
    let c = net(3, DType::F32);
    Checkpoint::load(&path)
        .unwrap()
        .load_into(&c, LoadOptions::default())
        .unwrap();
    assert_same(&b, &c, DType::F32);
    // Writing into a missing directory fails cleanly.
    assert!(save_checkpoint(&d.join("nope/m.safetensors"), &a, &SaveOptions::default()).is_err());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn reads_a_hand_written_file_and_rejects_bad_ones() {
    // {"a": F32 [2] at [0, 8], "b": BF16 [1, 1] at [8, 10]} written by hand, unpadded.
    let header = br#"{"__metadata__":{"format":"pt"},"b":{"dtype":"BF16","shape":[1,1],"data_offsets":[8,10]},"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
    let mut f = (header.len() as u64).to_le_bytes().to_vec();
    f.extend_from_slice(header);
    f.extend_from_slice(&1.5f32.to_le_bytes());
    f.extend_from_slice(&(-2.0f32).to_le_bytes());
    f.extend_from_slice(&[0x40, 0x40]); // bf16 3.0 = upper half of f32 0x40400000
    let st = deserialize(&f).unwrap();
    assert_eq!(st.metadata["format"], "pt");
    assert_eq!(st.tensors["a"].to_vec_f64(), [1.5, -2.0]);
    assert_eq!(st.tensors["b"].dtype(), DType::BF16);
    assert_eq!(st.tensors["b"].to_vec_f64(), [3.0]);
    // Our writer's output reads back the same.
    let again = deserialize(&serialize(&st.tensors, &st.metadata).unwrap()).unwrap();
    assert_eq!(again.tensors["a"].to_vec_f64(), [1.5, -2.0]);

    let err = |b: &[u8]| deserialize(b).unwrap_err().to_string();
    assert!(err(&f[..5]).contains("too short"));
    assert!(err(&f[..f.len() - 1]).contains("past the data"));
    assert!(err(&f[..20]).contains("truncated"));
    let mut huge = f.clone();
    huge[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(err(&huge).contains("limit"));
    let mut extra = f.clone();
    extra.push(0);
    assert!(err(&extra).contains("after the last tensor"));
    let mk = |h: &str, data: usize| {
        let mut v = (h.len() as u64).to_le_bytes().to_vec();
        v.extend_from_slice(h.as_bytes());
        v.extend(std::iter::repeat_n(0u8, data));
        v
    };
    assert!(err(&mk(
        r#"{"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
        8
    ))
    .contains("needs 12 bytes"));
    assert!(err(&mk(
        r#"{"a":{"dtype":"I8","shape":[1],"data_offsets":[0,1]}}"#,
        1
    ))
    .contains("unsupported dtype"));
    // An integer tensor is a BatchNorm's step count, never a weight.
    assert!(err(&mk(
        r#"{"fc.weight":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}}"#,
        8
    ))
    .contains("fc.weight: an integer (I64) tensor"));
    let ok = mk(
        r#"{"bn.num_batches_tracked":{"dtype":"I64","shape":[],"data_offsets":[0,8]}}"#,
        8,
    );
    assert_eq!(
        deserialize(&ok).unwrap().tensors["bn.num_batches_tracked"].to_vec_f64(),
        [0.0]
    );
    assert!(err(&mk(
        r#"{"a":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}}"#,
        4
    ))
    .contains("non-negative"));
    assert!(err(&mk(
        r#"{"a":{"dtype":"F32","shape":[4294967296,4294967296,16],"data_offsets":[0,4]}}"#,
        4
    ))
    .contains("overflow"));
    assert!(err(&mk(r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"b":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}"#, 4)).contains("overlaps"));
    assert!(err(&mk(
        r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#,
        8
    ))
    .contains("gap"));
    assert!(err(&mk(
        r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"a":{}}"#,
        4
    ))
    .contains("duplicate"));
    assert!(err(&mk(r#"{"a":"#, 0)).contains("not valid JSON"));
    assert!(err(&mk(r#"[1]"#, 0)).contains("not a JSON object"));
    let deep = format!("{}{}", "[".repeat(10000), "]".repeat(10000));
    assert!(err(&mk(&deep, 0)).contains("too deep"));
    // Errors from files name the file.
    let d = tmpdir("bad");
    let p = d.join("bad.safetensors");
    std::fs::write(&p, &f[..20]).unwrap();
    let e = Checkpoint::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("bad.safetensors") && e.contains("truncated"),
        "{e}"
    );
    assert!(Checkpoint::load(&d.join("missing.safetensors"))
        .unwrap_err()
        .to_string()
        .contains("cannot read"));
    // A device (read forever) or a directory is refused, not read.
    let e = Checkpoint::load(&d).unwrap_err().to_string();
    assert!(e.contains("not a regular file"), "{e}");
    if std::path::Path::new("/dev/zero").exists() {
        let e = Checkpoint::load(std::path::Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/dev/zero") && e.contains("not a regular file"),
            "{e}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}
