use super::*;
use proptest::prelude::*;

const IMAGE_TOPIC: &str = "/camera/rgb/image_raw/compressed";
const ODOM_TOPIC: &str = "/jackal_velocity_controller/odom";

fn image(i: u32) -> CompressedImage {
    CompressedImage {
        header: RosHeader {
            seq: i,
            stamp: Time::new(100 + i / 4, (i % 4) * 250_000_000),
            frame_id: "camera".into(),
        },
        format: "jpeg".into(),
        // Not a real JPEG: the reader does not decode images.
        data: (0..(50 + i)).map(|k| (k * 7 + i) as u8).collect(),
    }
}

fn odom(i: u32) -> Odometry {
    let yaw = 0.1 * i as f64;
    let mut cov = [0.0; 36];
    cov[0] = 0.01 * i as f64;
    cov[35] = -1.0;
    Odometry {
        header: RosHeader {
            seq: i,
            stamp: Time::new(100 + i / 10, (i % 10) * 100_000_000),
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        position: [i as f64, -(i as f64) * 0.5, 0.0],
        orientation: [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()],
        pose_covariance: cov,
        linear: [1.0, 0.0, 0.0],
        angular: [0.0, 0.0, 0.2],
        twist_covariance: cov,
    }
}

/// A bag of 12 images (4 Hz) and 30 odometry messages (10 Hz), written out of time order
/// and with a small chunk size so that it has several chunks.
fn sample_bag(chunk_size: usize) -> Vec<u8> {
    sample_bag_with(BagWriter::with_chunk_size(chunk_size))
}

fn sample_bag_with(mut w: BagWriter) -> Vec<u8> {
    let ci = w.add_connection(
        IMAGE_TOPIC,
        CompressedImage::TYPE,
        CompressedImage::MD5SUM,
        CompressedImage::DEFINITION,
    );
    let co = w.add_connection(
        ODOM_TOPIC,
        Odometry::TYPE,
        Odometry::MD5SUM,
        Odometry::DEFINITION,
    );
    for i in 0..30 {
        let o = odom(i);
        w.write(co, o.header.stamp, &o.encode()).unwrap();
    }
    for i in 0..12 {
        let m = image(i);
        w.write(ci, m.header.stamp, &m.encode()).unwrap();
    }
    w.finish()
}

#[test]
fn write_and_read_back() {
    for chunk_size in [1 << 20, 2000] {
        let bag = Bag::from_bytes(sample_bag(chunk_size)).unwrap();
        if chunk_size == 2000 {
            assert!(bag.chunk_count() > 3, "{}", bag.chunk_count());
        } else {
            assert_eq!(bag.chunk_count(), 1);
        }
        let c = bag.connections();
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].topic, IMAGE_TOPIC);
        assert_eq!(c[0].msg_type, "sensor_msgs/CompressedImage");
        assert_eq!(c[0].md5sum, CompressedImage::MD5SUM);
        assert_eq!(c[0].message_definition, CompressedImage::DEFINITION);
        assert_eq!(c[1].topic, ODOM_TOPIC);
        assert_eq!(bag.message_count(), 42);
        assert_eq!(
            bag.time_range(),
            Some((Time::new(100, 0), Time::new(102, 900_000_000)))
        );

        // Time order across topics and chunks.
        let msgs: Vec<Message> = bag.messages().collect::<Result<_, _>>().unwrap();
        assert!(msgs.windows(2).all(|w| w[0].time <= w[1].time));
        let (mut ni, mut no) = (0, 0);
        for m in &msgs {
            if m.conn == 0 {
                let img = CompressedImage::decode(&m.data).unwrap();
                assert_eq!(img, image(img.header.seq));
                assert_eq!(img.header.stamp, m.time);
                ni += 1;
            } else {
                let o = Odometry::decode(&m.data).unwrap();
                assert_eq!(o, odom(o.header.seq));
                assert!((o.yaw() - 0.1 * o.header.seq as f64).abs() < 1e-12);
                no += 1;
            }
        }
        assert_eq!((ni, no), (12, 30));
        let odoms: Vec<_> = bag
            .messages_on(&[ODOM_TOPIC])
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(odoms.len(), 30);
        assert_eq!(bag.connections_on(IMAGE_TOPIC).len(), 1);
    }
}

#[test]
fn open_from_a_file() {
    let dir = std::env::temp_dir().join(format!("humain-rosbag-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.bag");
    std::fs::write(&path, sample_bag(3000)).unwrap();
    let bag = Bag::open(&path).unwrap();
    assert_eq!(bag.message_count(), 42);
    let first = bag.messages().next().unwrap().unwrap();
    assert_eq!(first.time, Time::new(100, 0));
    // Truncated file: the error names the file and a byte offset.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = Bag::open(&path).unwrap_err();
    assert!(
        e.to_string().starts_with(&path.display().to_string()),
        "{e}"
    );
    assert!(e.message.contains("truncated"), "{e}");
    let e = Bag::open(dir.join("missing.bag")).unwrap_err();
    assert!(e.message.contains("cannot open"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bag_is_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Bag>();
}

#[test]
fn empty_bag() {
    let bag = Bag::from_bytes(BagWriter::new().finish()).unwrap();
    assert_eq!(bag.message_count(), 0);
    assert!(bag.connections().is_empty());
    assert_eq!(bag.time_range(), None);
}

/// Byte offset of the first chunk record (just after the 4096-byte bag header record).
const FIRST_RECORD: usize = 13 + 4096;

#[test]
fn corrupt_bags_are_errors_saying_what_and_where() {
    let good = sample_bag(1 << 20);
    // Not a bag.
    let e = Bag::from_bytes(b"#ROSBAG V1.2\nxxxx".to_vec()).unwrap_err();
    assert!(e.message.contains("not a ROS bag 2.0"), "{e}");
    let e = Bag::from_bytes(b"#ROS".to_vec()).unwrap_err();
    assert!(e.message.contains("too short"), "{e}");

    // Truncated inside the chunk.
    let e = Bag::from_bytes(good[..FIRST_RECORD + 500].to_vec()).unwrap_err();
    assert_eq!(e.offset, FIRST_RECORD as u64);
    assert!(
        e.message.contains("truncated: chunk record declares"),
        "{e}"
    );

    // Truncated exactly after the chunks (before the index): the header says so.
    let bag = Bag::from_bytes(good.clone()).unwrap();
    let last = bag
        .message_refs()
        .iter()
        .map(|m| m.offset + m.len as u64)
        .max()
        .unwrap();
    // Find the end of the chunk + its index records: scan records ourselves.
    let mut at = FIRST_RECORD;
    let rec_end = |at: usize| {
        let hl = u32::from_le_bytes(good[at..at + 4].try_into().unwrap()) as usize;
        let dl = u32::from_le_bytes(good[at + 4 + hl..at + 8 + hl].try_into().unwrap()) as usize;
        at + 8 + hl + dl
    };
    at = rec_end(at); // chunk
    assert!(at as u64 >= last);
    at = rec_end(rec_end(at)); // two index data records
    let e = Bag::from_bytes(good[..at].to_vec()).unwrap_err();
    assert!(e.message.contains("index should start"), "{e}");

    // A record inside the chunk whose data length is corrupted.
    let mut b = good.clone();
    let chunk_hl =
        u32::from_le_bytes(b[FIRST_RECORD..FIRST_RECORD + 4].try_into().unwrap()) as usize;
    let inner = FIRST_RECORD + 8 + chunk_hl; // first record in the chunk (a connection)
    let inner_hl = u32::from_le_bytes(b[inner..inner + 4].try_into().unwrap()) as usize;
    b[inner + 4 + inner_hl..inner + 8 + inner_hl].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = Bag::from_bytes(b).unwrap_err();
    assert_eq!(e.offset, inner as u64);
    assert!(e.message.contains("in the chunk at byte 4109"), "{e}");

    // Unknown op inside the chunk.
    let mut b = good.clone();
    let op_at = find(&b[inner..], b"op=").unwrap() + inner + 3;
    b[op_at] = 0x09;
    let e = Bag::from_bytes(b).unwrap_err();
    assert!(e.message.contains("op 0x09 record inside a chunk"), "{e}");

    // Unknown compressions are refused clearly.
    let mut b = good.clone();
    let c_at = find(&b, b"compression=none").unwrap() + 12;
    b[c_at..c_at + 4].copy_from_slice(b"zstd");
    let e = Bag::from_bytes(b).unwrap_err();
    assert!(
        e.message
            .contains("compressed with 'zstd' is not supported"),
        "{e}"
    );
    assert_eq!(e.offset, FIRST_RECORD as u64);
    // A name that is almost a known one is still refused, at the chunk.
    let mut b = good.clone();
    b[c_at..c_at + 4].copy_from_slice(b"lz4\0");
    let e = Bag::from_bytes(b).unwrap_err();
    assert_eq!(e.offset, FIRST_RECORD as u64, "{e}");

    // A message on a connection that does not exist.
    let mut b = good.clone();
    let msg = find(&b[inner..], &[b'o', b'p', b'=', OP_MSG_DATA]).unwrap() + inner;
    let conn_at = find(&b[msg..], b"conn=").unwrap() + msg + 5;
    b[conn_at..conn_at + 4].copy_from_slice(&77u32.to_le_bytes());
    let e = Bag::from_bytes(b).unwrap_err();
    assert!(e.message.contains("connection 77"), "{e}");

    // Decoders: truncated and over-long messages.
    let m = bag.messages().next().unwrap().unwrap();
    let e = Odometry::decode(&m.data[..m.data.len() - 1]).unwrap_err();
    assert!(e.contains("truncated"), "{e}");
    let mut long = m.data.clone();
    long.push(0);
    assert!(Odometry::decode(&long).unwrap_err().contains("left over"));
    let e = CompressedImage::decode(&m.data).unwrap_err();
    assert!(e.contains("sensor_msgs/CompressedImage"), "{e}");
}

#[test]
fn lz4_chunks() {
    let plain = Bag::from_bytes(sample_bag(2000)).unwrap();
    let want: Vec<Message> = plain.messages().collect::<Result<_, _>>().unwrap();
    let packed = sample_bag_with(BagWriter::with_chunk_size(2000).lz4_chunks());
    assert!(find(&packed, b"compression=lz4").is_some());
    let bag = Bag::from_bytes(packed.clone()).unwrap();
    assert_eq!(bag.chunk_count(), plain.chunk_count());
    assert_eq!(bag.connections(), plain.connections());
    let got: Vec<Message> = bag.messages().collect::<Result<_, _>>().unwrap();
    assert_eq!(got, want);
    // A corrupted byte inside an LZ4 chunk: the frame's checksum catches it, and the error
    // names the chunk record.
    let mut b = packed.clone();
    let i = FIRST_RECORD + 300;
    b[i] ^= 0x55;
    let e = Bag::from_bytes(b).unwrap_err();
    assert_eq!(e.offset, FIRST_RECORD as u64, "{e}");
    assert!(e.message.contains("lz4"), "{e}");
}

#[test]
fn bz2_bag_from_an_independent_writer() {
    // tests/fixtures/import/tiny_bz2.bag, made by make_bz2_bag.py with Python's bz2.
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/import/tiny_bz2.bag");
    let bag = Bag::open(&path).unwrap();
    assert_eq!(bag.chunk_count(), 2);
    assert_eq!(bag.connections().len(), 1);
    let c = &bag.connections()[0];
    assert_eq!(
        (c.topic.as_str(), c.msg_type.as_str()),
        ("/chatter", "std_msgs/String")
    );
    let msgs: Vec<Message> = bag.messages().collect::<Result<_, _>>().unwrap();
    assert_eq!(msgs.len(), 6);
    for (i, m) in msgs.iter().enumerate() {
        let mut r = RosReader::new(&m.data, "std_msgs/String");
        assert_eq!(r.string().unwrap(), format!("hello {i}"));
        r.end().unwrap();
        assert_eq!(
            m.time,
            Time::new(10 + i as u32 / 2, 500_000_000 * (i as u32 % 2))
        );
    }
    // Flip a byte inside the first compressed chunk: the bzip2 CRCs or structure catch it.
    let mut b = std::fs::read(&path).unwrap();
    b[FIRST_RECORD + 120] ^= 0x01;
    let e = Bag::from_bytes(b).unwrap_err();
    assert_eq!(e.offset, FIRST_RECORD as u64, "{e}");
    assert!(e.message.contains("bz2"), "{e}");
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256), ..ProptestConfig::default() })]

    #[test]
    fn corrupted_bags_never_panic(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        cut in any::<usize>(),
        lz4 in any::<bool>(),
    ) {
        let w = BagWriter::with_chunk_size(2000);
        let mut b = sample_bag_with(if lz4 { w.lz4_chunks() } else { w });
        // Corrupt mostly the interesting part (after the padded bag header).
        for (at, byte) in edits {
            let n = b.len() - FIRST_RECORD;
            let i = if at % 8 == 0 { at % b.len() } else { FIRST_RECORD + at % n };
            b[i] = byte;
        }
        if let Ok(bag) = Bag::from_bytes(b.clone()) {
            for m in bag.messages() {
                let m = m.unwrap();
                let _ = Odometry::decode(&m.data);
                let _ = CompressedImage::decode(&m.data);
            }
        }
        let n = b.len();
        let _ = Bag::from_bytes(b[..cut % n].to_vec());
    }

    #[test]
    fn corrupted_bz2_bag_never_panics(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
    ) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/import/tiny_bz2.bag");
        let mut b = std::fs::read(path).unwrap();
        for (at, byte) in edits {
            let n = b.len() - FIRST_RECORD;
            b[FIRST_RECORD + at % n] = byte;
        }
        if let Ok(bag) = Bag::from_bytes(b) {
            for m in bag.messages() {
                let _ = m;
            }
        }
    }

    #[test]
    fn random_bytes_after_magic_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..300)) {
        let mut b = MAGIC.to_vec();
        b.extend(tail);
        let _ = Bag::from_bytes(b);
    }

    #[test]
    fn decoders_never_panic(data in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = Odometry::decode(&data);
        let _ = CompressedImage::decode(&data);
    }
}
