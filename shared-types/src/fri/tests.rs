//! Golden tests on the absolute offsets of `docs/fri-1x.md` §4, round trips, robustness.

use super::*;
use proptest::prelude::*;

fn f32_at(b: &[u8], off: usize) -> f32 {
    f32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]])
}
fn u16_at(b: &[u8], off: usize) -> u16 {
    u16::from_le_bytes([b[off], b[off + 1]])
}
fn u32_at(b: &[u8], off: usize) -> u32 {
    u32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]])
}

/// An MSR whose every field holds a value derived from the documented absolute offset of
/// that field (arrays: offset of element j = base + 4 j).
fn patterned_msr() -> Msr {
    fn arr<const N: usize>(base: usize) -> [f32; N] {
        std::array::from_fn(|j| (base + 4 * j) as f32)
    }
    Msr {
        head: FriHeader {
            send_seq_count: 0x0102,
            refl_seq_count: 0x0304,
            packet_size: 916,
            datagram_id: 0x2006,
        },
        krl: FriKrlData {
            real_data: arr(8),
            int_data: std::array::from_fn(|j| -((72 + 4 * j) as i32)),
            bool_data: 0xA5C3,
            fill: 138,
        },
        intf: FriIntfState {
            timestamp: 140.0,
            state: 144,
            quality: 146,
            desired_msr_sample_time: 148.0,
            desired_cmd_sample_time: 152.0,
            safety_limits: 156.0,
            stat: FriIntfStatistics {
                answer_rate: 160.0,
                latency: 164.0,
                jitter: 168.0,
                miss_rate: 172.0,
                miss_counter: 176,
            },
        },
        robot: FriRobotState {
            power: 180,
            control: 182,
            error: 184,
            warning: 186,
            temperature: arr(188),
        },
        data: FriRobotData {
            msr_jnt_pos: arr(216),
            msr_cart_pos: arr(244),
            cmd_jnt_pos: arr(292),
            cmd_jnt_pos_fri_offset: arr(320),
            cmd_cart_pos: arr(348),
            cmd_cart_pos_fri_offset: arr(396),
            msr_jnt_trq: arr(444),
            est_ext_jnt_trq: arr(472),
            est_ext_tcp_ft: arr(500),
            jacobian: arr(524),
            mass_matrix: arr(692),
            gravity: arr(888),
        },
    }
}

fn patterned_cmd() -> Cmd {
    fn arr<const N: usize>(base: usize) -> [f32; N] {
        std::array::from_fn(|j| (base + 4 * j) as f32)
    }
    Cmd {
        head: FriHeader {
            send_seq_count: 0xFFFF,
            refl_seq_count: 7,
            packet_size: 376,
            datagram_id: 0x1005,
        },
        krl: FriKrlData {
            real_data: arr(8),
            int_data: std::array::from_fn(|j| (72 + 4 * j) as i32),
            bool_data: 136,
            fill: 138,
        },
        cmd: FriRobotCommand {
            cmd_flags: 0xDEAD_BEEF,
            jnt_pos: arr(144),
            cart_pos: arr(172),
            add_jnt_trq: arr(220),
            add_tcp_ft: arr(248),
            jnt_stiffness: arr(272),
            jnt_damping: arr(300),
            cart_stiffness: arr(328),
            cart_damping: arr(352),
        },
    }
}

#[test]
fn msr_golden_offsets() {
    let mut b = [0u8; MSR_SIZE];
    encode_msr(&patterned_msr(), &mut b);
    assert_eq!(&b[0..8], &[0x02, 0x01, 0x04, 0x03, 0x94, 0x03, 0x06, 0x20]);
    for j in 0..16 {
        assert_eq!(f32_at(&b, 8 + 4 * j), (8 + 4 * j) as f32);
        assert_eq!(u32_at(&b, 72 + 4 * j) as i32, -((72 + 4 * j) as i32));
    }
    assert_eq!(u16_at(&b, 136), 0xA5C3);
    assert_eq!(u16_at(&b, 138), 138);
    for off in [140, 148, 152, 156, 160, 164, 168, 172] {
        assert_eq!(f32_at(&b, off), off as f32, "float at {off}");
    }
    for off in [144, 146, 180, 182, 184, 186] {
        assert_eq!(u16_at(&b, off), off as u16, "u16 at {off}");
    }
    assert_eq!(u32_at(&b, 176), 176);
    // Every float array: element j at base + 4 j, up to the last byte of gravity (915).
    for (base, n) in [
        (188, 7),
        (216, 7),
        (244, 12),
        (292, 7),
        (320, 7),
        (348, 12),
        (396, 12),
        (444, 7),
        (472, 7),
        (500, 6),
        (524, 42),
        (692, 49),
        (888, 7),
    ] {
        for j in 0..n {
            assert_eq!(
                f32_at(&b, base + 4 * j),
                (base + 4 * j) as f32,
                "array at {base}[{j}]"
            );
        }
    }
    assert_eq!(888 + 4 * 7, MSR_SIZE);
    assert_eq!(decode_msr(&b).unwrap(), patterned_msr());
}

#[test]
fn cmd_golden_offsets() {
    let mut b = [0u8; CMD_SIZE];
    encode_cmd(&patterned_cmd(), &mut b);
    assert_eq!(&b[0..8], &[0xFF, 0xFF, 0x07, 0x00, 0x78, 0x01, 0x05, 0x10]);
    assert_eq!(u16_at(&b, 136), 136);
    assert_eq!(u16_at(&b, 138), 138);
    assert_eq!(u32_at(&b, 140), 0xDEAD_BEEF);
    for (base, n) in [
        (8, 16),
        (144, 7),
        (172, 12),
        (220, 7),
        (248, 6),
        (272, 7),
        (300, 7),
        (328, 6),
        (352, 6),
    ] {
        for j in 0..n {
            assert_eq!(
                f32_at(&b, base + 4 * j),
                (base + 4 * j) as f32,
                "array at {base}[{j}]"
            );
        }
    }
    for j in 0..16 {
        assert_eq!(u32_at(&b, 72 + 4 * j), (72 + 4 * j) as u32);
    }
    assert_eq!(352 + 4 * 6, CMD_SIZE);
    assert_eq!(decode_cmd(&b).unwrap(), patterned_cmd());
}

#[test]
fn byte_order_self_test_is_pi() {
    // KUKA's self test: uint32 0x40490FDB is bytes DB 0F 49 40 and reads as pi.
    let mut msr = Msr::default();
    msr.intf.timestamp = f32::from_bits(0x4049_0FDB);
    let mut b = [0u8; MSR_SIZE];
    encode_msr(&msr, &mut b);
    assert_eq!(&b[140..144], &[0xDB, 0x0F, 0x49, 0x40]);
    let t = decode_msr(&b).unwrap().intf.timestamp;
    assert_eq!(t, std::f32::consts::PI);
}

#[test]
fn defaults_carry_correct_header() {
    let mut b = [0u8; MSR_SIZE];
    encode_msr(&Msr::default(), &mut b);
    assert_eq!(&b[4..8], &[0x94, 0x03, 0x06, 0x20]);
    let mut c = [0u8; CMD_SIZE];
    encode_cmd(&Cmd::default(), &mut c);
    assert_eq!(&c[4..8], &[0x78, 0x01, 0x05, 0x10]);
}

#[test]
fn wrong_size_and_id_are_errors() {
    let mut b = [0u8; MSR_SIZE];
    encode_msr(&Msr::default(), &mut b);
    assert!(matches!(
        decode_msr(&b[..915]),
        Err(FriError::WrongSize {
            got: 915,
            expected: 916,
            ..
        })
    ));
    assert!(matches!(decode_cmd(&b), Err(FriError::WrongSize { .. })));
    b[6] = 0x05;
    b[7] = 0x10;
    let e = decode_msr(&b).unwrap_err();
    assert!(matches!(e, FriError::WrongId { got: 0x1005, .. }));
    assert!(e.to_string().contains("byte offset 6"), "{e}");
    let mut c = [0u8; CMD_SIZE];
    encode_cmd(&Cmd::default(), &mut c);
    c[6] = 0;
    assert!(matches!(
        decode_cmd(&c),
        Err(FriError::WrongId { got: 0x1000, .. })
    ));
    assert!(decode_msr(&[]).is_err());
    assert!(decode_cmd(&[0u8; 7]).is_err());
    assert!(peek_header(&[0u8; 7]).is_none());
}

#[test]
fn packet_size_field_does_not_decide_validity() {
    let mut msr = Msr::default();
    msr.head.packet_size = 1;
    let mut b = [0u8; MSR_SIZE];
    encode_msr(&msr, &mut b);
    assert_eq!(decode_msr(&b).unwrap().head.packet_size, 1);
}

#[test]
fn krl_bools_map_bit_i_to_index_i_plus_1() {
    let mut k = FriKrlData::default();
    k.set_bool(0, true);
    k.set_bool(15, true);
    k.set_bool(16, true);
    assert_eq!(k.bool_data, 0x8001);
    assert!(k.bool_at(15) && !k.bool_at(1) && !k.bool_at(16));
    k.set_bool(0, false);
    assert_eq!(k.bool_data, 0x8000);
}

#[test]
fn json_uses_c_names_and_round_trips_special_floats() {
    let mut cmd = patterned_cmd();
    cmd.cmd.jnt_pos[0] = 0.1;
    cmd.cmd.jnt_pos[1] = f32::NAN;
    cmd.cmd.jnt_pos[2] = f32::NEG_INFINITY;
    cmd.cmd.jnt_pos[3] = f32::from_bits(0xFFC0_1234);
    cmd.cmd.jnt_pos[4] = -0.0;
    cmd.cmd.jnt_pos[5] = f32::MIN_POSITIVE / 4.0; // subnormal
    let text = serde_json::to_string(&cmd).unwrap();
    for name in [
        "sendSeqCount",
        "reflSeqCount",
        "packetSize",
        "datagramId",
        "realData",
        "intData",
        "boolData",
        "cmdFlags",
        "jntPos",
        "cartPos",
        "addJntTrq",
        "addTcpFT",
        "jntStiffness",
        "jntDamping",
        "cartStiffness",
        "cartDamping",
    ] {
        assert!(
            text.contains(&format!("\"{name}\"")),
            "{name} missing in {text}"
        );
    }
    let back: Cmd = serde_json::from_str(&text).unwrap();
    let (mut a, mut b) = ([0u8; CMD_SIZE], [0u8; CMD_SIZE]);
    encode_cmd(&cmd, &mut a);
    encode_cmd(&back, &mut b);
    assert_eq!(a, b);
    let msr_text = serde_json::to_string(&patterned_msr()).unwrap();
    for name in [
        "estExtTcpFT",
        "msrJntPos",
        "cmdJntPosFriOffset",
        "cmdCartPosFriOffset",
        "massMatrix",
        "desiredMsrSampleTime",
        "answerRate",
        "missCounter",
        "temperature",
    ] {
        assert!(msr_text.contains(&format!("\"{name}\"")), "{name} missing");
    }
}

#[test]
fn json_rejects_wrong_lengths_and_unknown_keys() {
    assert!(serde_json::from_str::<Cmd>(r#"{"cmd":{"jntPos":[1,2,3]}}"#).is_err());
    assert!(serde_json::from_str::<Cmd>(r#"{"cmd":{"jntPos":[1,2,3,4,5,6,7,8]}}"#).is_err());
    assert!(serde_json::from_str::<Cmd>(r#"{"cmd":{"jntpos":[1,2,3,4,5,6,7]}}"#).is_err());
    assert!(serde_json::from_str::<Msr>(r#"{"head":{"packetSize":70000}}"#).is_err());
    assert!(serde_json::from_str::<Msr>(r#"{"data":{"gravity":[1e39,0,0,0,0,0,0]}}"#).is_err());
    let c: Cmd = serde_json::from_str(r#"{"cmd":{"jntPos":[1,2,3,4,5,6,"inf"]}}"#).unwrap();
    assert_eq!(c.cmd.jnt_pos[6], f32::INFINITY);
    assert_eq!(c.head.packet_size, 376);
}

fn arb_msr() -> impl Strategy<Value = Msr> {
    prop::collection::vec(any::<u8>(), MSR_SIZE).prop_map(|mut v| {
        v[6] = 0x06;
        v[7] = 0x20;
        decode_msr(&v).unwrap()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10_000))]

    #[test]
    fn msr_bytes_round_trip(bytes in prop::collection::vec(any::<u8>(), MSR_SIZE)) {
        let mut bytes = bytes;
        bytes[6] = 0x06;
        bytes[7] = 0x20;
        let m = decode_msr(&bytes).unwrap();
        let mut out = [0u8; MSR_SIZE];
        encode_msr(&m, &mut out);
        prop_assert_eq!(&out[..], &bytes[..]);
        // and through JSON, byte-identical (NaN payloads included)
        let j = serde_json::to_string(&m).unwrap();
        let back: Msr = serde_json::from_str(&j).unwrap();
        let mut out2 = [0u8; MSR_SIZE];
        encode_msr(&back, &mut out2);
        prop_assert_eq!(&out2[..], &bytes[..]);
    }

    #[test]
    fn cmd_bytes_round_trip(bytes in prop::collection::vec(any::<u8>(), CMD_SIZE)) {
        let mut bytes = bytes;
        bytes[6] = 0x05;
        bytes[7] = 0x10;
        let c = decode_cmd(&bytes).unwrap();
        let mut out = [0u8; CMD_SIZE];
        encode_cmd(&c, &mut out);
        prop_assert_eq!(&out[..], &bytes[..]);
        let j = serde_json::to_string(&c).unwrap();
        let back: Cmd = serde_json::from_str(&j).unwrap();
        let mut out2 = [0u8; CMD_SIZE];
        encode_cmd(&back, &mut out2);
        prop_assert_eq!(&out2[..], &bytes[..]);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1200)) {
        let m = decode_msr(&bytes);
        let c = decode_cmd(&bytes);
        prop_assert!(m.is_err() || bytes.len() == MSR_SIZE);
        prop_assert!(c.is_err() || bytes.len() == CMD_SIZE);
        let _ = peek_header(&bytes);
    }

    #[test]
    fn struct_round_trip(m in arb_msr()) {
        let mut b = [0u8; MSR_SIZE];
        encode_msr(&m, &mut b);
        let back = decode_msr(&b).unwrap();
        let mut b2 = [0u8; MSR_SIZE];
        encode_msr(&back, &mut b2);
        prop_assert_eq!(&b[..], &b2[..]);
    }
}
