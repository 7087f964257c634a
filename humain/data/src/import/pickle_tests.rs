use super::*;
use proptest::prelude::*;

fn fixture(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/import")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn s(x: &str) -> PyValue {
    PyValue::Str(x.to_string())
}

fn err_of(bytes: &[u8]) -> PickleError {
    match from_bytes(bytes) {
        Ok(v) => panic!("expected an error, got {v:?}"),
        Err(e) => e,
    }
}

// ---- hand-written streams, one family of opcodes at a time ----

#[test]
fn scalars_protocol_2() {
    // PROTO 2, MARK, BININT1 7, BININT2 0x1234, BININT -2, LONG1 (2 bytes, -256),
    // NONE, NEWTRUE, NEWFALSE, BINFLOAT 1.5, TUPLE, STOP
    let mut b = vec![0x80, 2, b'(', b'K', 7, b'M', 0x34, 0x12, b'J'];
    b.extend((-2i32).to_le_bytes());
    b.extend([0x8a, 2, 0x00, 0xff, b'N', 0x88, 0x89, b'G']);
    b.extend(1.5f64.to_be_bytes());
    b.extend([b't', b'.']);
    assert_eq!(
        from_bytes(&b).unwrap(),
        PyValue::Tuple(vec![
            PyValue::Int(7),
            PyValue::Int(0x1234),
            PyValue::Int(-2),
            PyValue::Int(-256),
            PyValue::None,
            PyValue::Bool(true),
            PyValue::Bool(false),
            PyValue::Float(1.5),
        ])
    );
}

#[test]
fn long_encodings() {
    assert_eq!(long_le(&[]), Some(0));
    assert_eq!(long_le(&[0xff]), Some(-1));
    assert_eq!(long_le(&[0x80, 0x00]), Some(128));
    assert_eq!(long_le(&[0, 0, 0, 0, 0, 0, 0, 0x80]), Some(i64::MIN));
    // 2**63 needs 9 bytes and does not fit.
    assert_eq!(long_le(&[0, 0, 0, 0, 0, 0, 0, 0x80, 0]), None);
    // -1 padded to 10 bytes still fits.
    assert_eq!(long_le(&[0xff; 10]), Some(-1));
    // LONG4 of 9 bytes that does not fit: an error naming the opcode.
    let mut b = vec![0x80, 2, 0x8b, 9, 0, 0, 0];
    b.extend([0, 0, 0, 0, 0, 0, 0, 0, 1, b'.']);
    let e = err_of(&b);
    assert!(e.message.contains("LONG4"), "{e}");
    assert_eq!(e.offset, 2);
}

#[test]
fn text_opcodes_protocol_0() {
    let b = b"(I12\nI01\nL-7L\nF0.25\nS'a\\'b\\x41'\nVh\\u00e9\nN\x88t.";
    assert_eq!(
        from_bytes(b).unwrap(),
        PyValue::Tuple(vec![
            PyValue::Int(12),
            PyValue::Bool(true),
            PyValue::Int(-7),
            PyValue::Float(0.25),
            s("a'bA"),
            s("h\u{e9}"),
            PyValue::None,
            PyValue::Bool(true),
        ])
    );
}

#[test]
fn strings_and_bytes() {
    let mut b = vec![0x80, 4, b'('];
    b.extend([0x8c, 2, b'h', b'i']); // SHORT_BINUNICODE
    b.extend([b'X', 1, 0, 0, 0, b'z']); // BINUNICODE
    b.extend([0x8d, 1, 0, 0, 0, 0, 0, 0, 0, b'q']); // BINUNICODE8
    b.extend([b'C', 2, 0, 255]); // SHORT_BINBYTES
    b.extend([b'B', 1, 0, 0, 0, 9]); // BINBYTES
    b.extend([0x8e, 1, 0, 0, 0, 0, 0, 0, 0, 8]); // BINBYTES8
    b.extend([0x96, 1, 0, 0, 0, 0, 0, 0, 0, 7]); // BYTEARRAY8
    b.extend([b'U', 2, b'o', b'k']); // SHORT_BINSTRING (Python 2 str)
    b.extend([b'T', 1, 0, 0, 0, 0xe9]); // BINSTRING, not UTF-8 -> bytes
    b.extend([b'l', b'.']);
    assert_eq!(
        from_bytes(&b).unwrap(),
        PyValue::List(vec![
            s("hi"),
            s("z"),
            s("q"),
            PyValue::Bytes(vec![0, 255]),
            PyValue::Bytes(vec![9]),
            PyValue::Bytes(vec![8]),
            PyValue::Bytes(vec![7]),
            s("ok"),
            PyValue::Bytes(vec![0xe9]),
        ])
    );
    // Invalid UTF-8 in a unicode opcode.
    let e = err_of(&[0x80, 4, 0x8c, 1, 0xff, b'.']);
    assert!(e.message.contains("UTF-8"), "{e}");
}

#[test]
fn containers_memo_and_marks() {
    // {'a': [1, 2, 3], 'b': <same list>, 5: (), 'a': overwritten keeps first position}
    let b = [
        0x80, 4, 0x95, 31, 0, 0, 0, 0, 0, 0, 0, // PROTO 4, FRAME 31 (the rest)
        b'}', 0x94, // EMPTY_DICT, MEMOIZE 0
        b'(', // MARK
        0x8c, 1, b'a', 0x94, // 'a' memo 1
        b']', 0x94, // EMPTY_LIST memo 2
        b'K', 1, b'a', // APPEND 1
        b'(', b'K', 2, b'K', 3, b'e', // APPENDS 2 3
        0x8c, 1, b'b', b'h', 2, // 'b' BINGET 2
        b'K', 5, b')', // 5: ()
        b'h', 1, b'N', // 'a': None (overwrite)
        b'u', // SETITEMS
        b'.',
    ];
    let v = from_bytes(&b).unwrap();
    let list = PyValue::List(vec![PyValue::Int(1), PyValue::Int(2), PyValue::Int(3)]);
    assert_eq!(
        v,
        PyValue::Dict(vec![
            (DictKey::Str("a".into()), PyValue::None),
            (DictKey::Str("b".into()), list),
            (DictKey::Int(5), PyValue::Tuple(vec![])),
        ])
    );
    // PUT/GET text forms, LONG_BINPUT/LONG_BINGET, DUP, POP, POP_MARK, TUPLE1-3, DICT, LIST.
    let b = b"(K\x01p7\n0g7\nr\x09\x00\x00\x00j\x09\x00\x00\x002\x85K\x02K\x03\x86K\x04K\x05K\x06\x87(K\x09K\x091(X\x01\x00\x00\x00kK\x08d(K\x01lt.";
    // Stack: 1 put7, pop, get7 -> 1, rput9, rget9 -> 1,1 ; DUP -> 1,1,1 ; TUPLE1 -> 1,1,(1,)
    let v = from_bytes(b).unwrap();
    let i = PyValue::Int;
    assert_eq!(
        v,
        PyValue::Tuple(vec![
            i(1),
            i(1),
            PyValue::Tuple(vec![i(1)]),
            PyValue::Tuple(vec![i(2), i(3)]),
            PyValue::Tuple(vec![i(4), i(5), i(6)]),
            PyValue::Dict(vec![(DictKey::Str("k".into()), i(8))]),
            PyValue::List(vec![i(1)]),
        ])
    );
}

#[test]
fn stack_errors_are_errors() {
    // Underflow, missing mark, STOP with leftovers, GET of an unknown key, odd SETITEMS.
    for (b, what) in [
        (&b"\x80\x02."[..], "underflow"),
        (b"\x80\x02K\x01t.", "MARK"),
        (b"\x80\x02K\x01K\x02.", "left on the stack"),
        (b"\x80\x02h\x05.", "never stored"),
        (b"\x80\x02}(K\x01u.", "odd"),
        (b"\x80\x02K\x01K\x02s.", "underflow"),
        (b"\x80\x02]K\x01K\x02s.", "not a dict"),
        (b"\x80\x02}K\x01a.", "not a list"),
        (b"\x80\x02}]K\x01s.", "key must be"),
        (b"\x80\x06N.", "protocol 6"),
        (b"\x80\x02\xffN.", "unknown opcode 0xff"),
    ] {
        let e = err_of(b);
        assert!(e.message.contains(what), "{what}: {e}");
    }
}

#[test]
fn truncation_is_an_error_with_offset() {
    let e = err_of(&[0x80, 2, b'X', 100, 0, 0, 0, b'a']);
    assert!(e.message.contains("truncated"), "{e}");
    assert_eq!(e.offset, 2);
    let e = err_of(&[0x80, 2, b'N']);
    assert!(e.message.contains("before STOP"), "{e}");
    let e = err_of(&[
        0x80, 5, 0x95, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
    ]);
    assert!(e.message.contains("truncated"), "{e}");
    // A huge declared length must not allocate: it is refused before reading.
    let e = err_of(&[
        0x80, 4, 0x8e, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x7f,
    ]);
    assert!(e.message.contains("truncated"), "{e}");
    let e = err_of(b"(I12");
    assert!(e.message.contains("newline"), "{e}");
}

#[test]
fn refuses_code() {
    // os.system('echo pwned') at protocol 0: GLOBAL 'os system' + REDUCE.
    let e = err_of(b"cos\nsystem\n(S'echo pwned'\ntR.");
    assert_eq!(e.offset, 0);
    assert!(e.message.contains("GLOBAL of os.system refused"), "{e}");
    // posix.system, as Python really writes it on Linux, at protocol 2.
    let e = err_of(b"\x80\x02cposix\nsystem\nq\x00X\x04\x00\x00\x00echo\x85R.");
    assert!(e.message.contains("posix.system"), "{e}");
    assert_eq!(e.offset, 2);
    // builtins.eval through STACK_GLOBAL (protocol 4).
    let e = err_of(b"\x80\x04\x8c\x08builtins\x8c\x04eval\x93\x8c\x031+1\x85R.");
    assert!(
        e.message.contains("STACK_GLOBAL of builtins.eval refused"),
        "{e}"
    );
    assert_eq!(e.offset, 18);
    // INST names its class; OBJ, NEWOBJ, NEWOBJ_EX, PERSID, BINPERSID, EXT1 are refused.
    let e = err_of(b"(ios\nsystem\n.");
    assert!(e.message.contains("INST of os.system"), "{e}");
    for (b, name) in [
        (&b"\x80\x02(o."[..], "OBJ"),
        (b"\x80\x02N)\x81.", "NEWOBJ"),
        (b"\x80\x04N))\x92.", "NEWOBJ_EX"),
        (b"Pabc\n.", "PERSID"),
        (b"\x80\x02NQ.", "BINPERSID"),
        (b"\x80\x02\x82\x01.", "EXT1"),
        (b"\x80\x02\x83\x01\x00.", "EXT2"),
        (b"\x80\x02\x84\x01\x00\x00\x00.", "EXT4"),
        (b"\x80\x04\x8f.", "EMPTY_SET"),
    ] {
        let e = err_of(b);
        assert!(e.message.contains(name), "{name}: {e}");
    }
    // A known global is still not callable as anything else: calling a dtype, BUILD on a
    // dict, reconstruct with a class other than ndarray.
    let e = err_of(b"\x80\x02}}b.");
    assert!(e.message.contains("BUILD on a dict"), "{e}");
    let e = err_of(b"\x80\x02cnumpy.core.multiarray\n_reconstruct\nK\x00K\x00K\x00\x87R.");
    assert!(
        e.message.contains("only accepted with numpy.ndarray"),
        "{e}"
    );
    let e = err_of(b"\x80\x02cnumpy\ndtype\nX\x02\x00\x00\x00O8\x85R.");
    assert!(e.message.contains("\"O8\" refused"), "{e}");
}

// ---- real pickles from Python (see tests/fixtures/import/make_pickles.py) ----

fn expected_plain() -> PyValue {
    let shared = PyValue::List(vec![PyValue::Int(1), PyValue::Int(2)]);
    let k = |x: &str| DictKey::Str(x.into());
    PyValue::Dict(vec![
        (k("name"), s("traj")),
        (k("n"), PyValue::Int(3)),
        (k("neg"), PyValue::Int(-5)),
        (k("big"), PyValue::Int(1 << 40)),
        (k("f"), PyValue::Float(1.5)),
        (k("ok"), PyValue::Bool(true)),
        (k("no"), PyValue::Bool(false)),
        (k("none"), PyValue::None),
        (
            k("list"),
            PyValue::List(vec![PyValue::Int(1), PyValue::Float(2.5), s("x")]),
        ),
        (
            k("tuple"),
            PyValue::Tuple(vec![PyValue::Int(1), PyValue::Int(2)]),
        ),
        (k("bytes"), PyValue::Bytes(vec![0, 255])),
        (DictKey::Int(7), s("int key")),
        (k("unicode"), s("h\u{e9}llo \u{2713}")),
        (k("shared_a"), shared.clone()),
        (k("shared_b"), shared),
    ])
}

#[test]
fn python_plain_pickles_all_protocols() {
    for proto in 0..=5 {
        let v = from_bytes(&fixture(&format!("plain_p{proto}.pkl")))
            .unwrap_or_else(|e| panic!("protocol {proto}: {e}"));
        assert_eq!(v, expected_plain(), "protocol {proto}");
    }
}

#[test]
fn python_traj_data_pickles() {
    for proto in [2, 4, 5] {
        let v = from_bytes(&fixture(&format!("traj_data_p{proto}.pkl")))
            .unwrap_or_else(|e| panic!("protocol {proto}: {e}"));
        let PyValue::Array(pos) = v.get("position").unwrap() else {
            panic!("position is not an array")
        };
        assert_eq!(pos.dtype, Dtype::F64);
        assert_eq!(pos.shape, vec![5, 2]);
        let want: Vec<f64> = (0..5)
            .flat_map(|i| [i as f64 * 0.5, i as f64 * -0.25])
            .collect();
        assert_eq!(pos.to_f64(), want);
        let PyValue::Array(yaw) = v.get("yaw").unwrap() else {
            panic!("yaw is not an array")
        };
        assert_eq!(yaw.dtype, Dtype::F32);
        let want: Vec<f32> = (0..5).map(|i| (i as f64 * 0.1) as f32).collect();
        assert_eq!(yaw.data, ArrayData::F32(want));
        assert_eq!(v.get("yaw").unwrap().to_f64_array().unwrap().0, vec![5]);
    }
}

#[test]
fn python_array_pickles() {
    for proto in [2, 5] {
        let v = from_bytes(&fixture(&format!("arrays_p{proto}.pkl")))
            .unwrap_or_else(|e| panic!("protocol {proto}: {e}"));
        let arr = |k: &str| match v.get(k) {
            Some(PyValue::Array(a)) => a.clone(),
            other => panic!("{k}: {other:?}"),
        };
        let a = arr("i32_fortran");
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(
            a.data,
            ArrayData::I32(vec![0, 1, 2, 3, 4, 5]),
            "C order out"
        );
        assert_eq!(arr("i64").data, ArrayData::I64(vec![-1, 1 << 40]));
        let a = arr("u8");
        assert_eq!(
            (a.shape.clone(), a.data),
            (vec![2, 2], ArrayData::U8(vec![0, 1, 2, 3]))
        );
        assert_eq!(arr("bool").data, ArrayData::Bool(vec![true, false, true]));
        assert_eq!(arr("f64_big_endian").data, ArrayData::F64(vec![1.0, -2.0]));
        let a = arr("zero_d");
        assert!(a.shape.is_empty());
        assert_eq!(a.data, ArrayData::F64(vec![3.25]));
        let a = arr("empty");
        assert_eq!(a.shape, vec![0, 2]);
        assert!(a.is_empty());
        assert_eq!(
            v.get("scalars").unwrap(),
            &PyValue::List(vec![
                PyValue::Float(0.5),
                PyValue::Int(-3),
                PyValue::Float(2.0)
            ])
        );
    }
}

#[test]
fn python_out_of_band_buffers() {
    let p = fixture("oob_p5.pkl");
    let e = from_bytes(&p).unwrap_err();
    assert!(e.message.contains("NEXT_BUFFER"), "{e}");
    let buf = fixture("oob_p5.buf0");
    let v = from_bytes_with_buffers(&p, &[&buf]).unwrap();
    let PyValue::Array(a) = v else { panic!() };
    assert_eq!(a.shape, vec![2, 3]);
    assert_eq!(a.data, ArrayData::F32(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]));
}

#[test]
fn python_object_array_refused() {
    let e = from_bytes(&fixture("object_array_p2.pkl")).unwrap_err();
    assert!(e.message.contains("\"O8\" refused"), "{e}");
}

#[test]
fn python2_style_numpy_pickle() {
    // What Python 2 writes at protocol 2: Python 2 str (SHORT_BINSTRING) for the type code,
    // byte order and data, ints for dtype's align/copy flags.
    let mut b = b"\x80\x02cnumpy.core.multiarray\n_reconstruct\nq\x01cnumpy\nndarray\nq\x02K\x00\x85U\x01b\x87Rq\x03(K\x01K\x02\x85cnumpy\ndtype\nU\x02f8K\x00K\x01\x87R(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb\x89U\x10".to_vec();
    b.extend(1.0f64.to_le_bytes());
    b.extend(2.0f64.to_le_bytes());
    b.extend(b"tb.");
    let PyValue::Array(a) = from_bytes(&b).unwrap() else {
        panic!()
    };
    assert_eq!((a.shape, a.data), (vec![2], ArrayData::F64(vec![1.0, 2.0])));
    // A shape that disagrees with the data is refused, naming the mismatch.
    let at = b.windows(5).position(|w| w == b"K\x01K\x02\x85").unwrap();
    b[at + 3] = 3; // shape (3,)
    let e = from_bytes(&b).unwrap_err();
    assert!(e.message.contains("needs 24 bytes, data has 16"), "{e}");
}

#[test]
fn codec_and_bytes_globals_are_narrow() {
    // bytes() is b''; _codecs.encode only with latin1.
    assert_eq!(
        from_bytes(b"\x80\x02c__builtin__\nbytes\n)R.").unwrap(),
        PyValue::Bytes(vec![])
    );
    assert_eq!(
        from_bytes(
            b"\x80\x02c_codecs\nencode\nX\x02\x00\x00\x00\xc3\xbfX\x06\x00\x00\x00latin1\x86R."
        )
        .unwrap(),
        PyValue::Bytes(vec![0xff])
    );
    let e = err_of(b"\x80\x02c_codecs\nencode\nX\x01\x00\x00\x00aX\x05\x00\x00\x00rot13\x86R.");
    assert!(e.message.contains("encode(str, 'latin1')"), "{e}");
    // A dtype never reaches the result on its own, nor does a global.
    let e = err_of(b"\x80\x02cnumpy\ndtype\nX\x02\x00\x00\x00f8\x85R.");
    assert!(e.message.contains("bare numpy dtype"), "{e}");
    let e = err_of(b"\x80\x02cnumpy\nndarray\n.");
    assert!(e.message.contains("bare global"), "{e}");
}

#[test]
fn nested_lists_to_f64_array() {
    let v = PyValue::List(vec![
        PyValue::List(vec![PyValue::Int(1), PyValue::Float(2.0)]),
        PyValue::Tuple(vec![PyValue::Float(3.0), PyValue::Int(4)]),
    ]);
    assert_eq!(
        v.to_f64_array(),
        Some((vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]))
    );
    let ragged = PyValue::List(vec![
        PyValue::List(vec![PyValue::Int(1)]),
        PyValue::List(vec![]),
    ]);
    assert_eq!(ragged.to_f64_array(), None);
    // A list of arrays (e.g. positions appended one by one) stacks like NumPy would.
    let row = |a: f64, b: f64| {
        PyValue::Array(NdArray {
            dtype: Dtype::F64,
            shape: vec![2],
            data: ArrayData::F64(vec![a, b]),
        })
    };
    let v = PyValue::List(vec![row(1.0, 2.0), row(3.0, 4.0), row(5.0, 6.0)]);
    assert_eq!(
        v.to_f64_array(),
        Some((vec![3, 2], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
    );
    assert_eq!(
        PyValue::List(vec![]).to_f64_array(),
        Some((vec![0], vec![]))
    );
}

#[test]
fn accessors() {
    let v = from_bytes(&fixture("plain_p4.pkl")).unwrap();
    assert_eq!(v.get("name").and_then(PyValue::as_str), Some("traj"));
    assert_eq!(v.get_int(7).and_then(PyValue::as_str), Some("int key"));
    assert_eq!(
        v.get("list").and_then(PyValue::as_seq).map(|s| s.len()),
        Some(3)
    );
    assert_eq!(v.get("missing"), None);
    assert_eq!(v.type_name(), "dict");
}

#[test]
fn deep_and_cyclic_structures_are_errors() {
    // 100000 nested EMPTY_LIST/APPEND would recurse deeply; must be an error, not a crash.
    let mut b = vec![0x80, 2];
    b.extend(std::iter::repeat_n(b']', 100_000));
    b.extend(std::iter::repeat_n(b'a', 99_999));
    b.push(b'.');
    let e = err_of(&b);
    assert!(e.message.contains("nested deeper"), "{e}");
    // A list that contains itself.
    let e = err_of(b"\x80\x02]q\x00h\x00a.");
    assert!(e.message.contains("contains itself"), "{e}");
    // Exponential sharing: l1 = [l0, l0], l2 = [l1, l1], ... 60 levels.
    let mut b = vec![0x80, 2, b']', b'q', 0, b'0'];
    for i in 1..60u8 {
        b.extend([b'h', i - 1, b'h', i - 1, 0x86, b'q', i, b'0']);
    }
    b.extend([b'h', 59, b'.']);
    let e = err_of(&b);
    assert!(e.message.contains("far larger"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(512), ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..256)) {
        let _ = from_bytes(&b);
        let mut p = vec![0x80, 4];
        p.extend(&b);
        let _ = from_bytes(&p);
    }

    #[test]
    fn corrupted_real_pickles_never_panic(
        which in 0usize..6,
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        cut in any::<usize>(),
    ) {
        let names = ["plain_p0.pkl", "plain_p2.pkl", "plain_p5.pkl", "traj_data_p2.pkl",
                     "arrays_p2.pkl", "arrays_p5.pkl"];
        let mut b = fixture(names[which]);
        for (at, byte) in edits {
            let n = b.len();
            b[at % n] = byte;
        }
        let _ = from_bytes(&b);
        let n = b.len();
        let _ = from_bytes(&b[..cut % n]);
    }
}
