//! Byte-level tests of every packet against layouts written out by hand from REFERENCE §5
//! (not produced by the encoder under test).

use super::wire::*;

const F1: [u8; 4] = [0x3F, 0x80, 0x00, 0x00]; // 1.0
const FM2: [u8; 4] = [0xC0, 0x00, 0x00, 0x00]; // -2.0
const FH: [u8; 4] = [0x3F, 0x00, 0x00, 0x00]; // 0.5
const F180: [u8; 4] = [0x43, 0x34, 0x00, 0x00]; // 180.0
const FM90: [u8; 4] = [0xC2, 0xB4, 0x00, 0x00]; // -90.0
const F10: [u8; 4] = [0x41, 0x20, 0x00, 0x00]; // 10.0
const FQ: [u8; 4] = [0x3E, 0x80, 0x00, 0x00]; // 0.25
const F15: [u8; 4] = [0x3F, 0xC0, 0x00, 0x00]; // 1.5
const F0: [u8; 4] = [0; 4];

fn cat(parts: &[&[u8]]) -> Vec<u8> {
    parts.concat()
}

#[rustfmt::skip]
fn status_bytes() -> Vec<u8> {
    cat(&[
        &[0, 0, 0, 0],             // 0 type: status
        &[0, 0, 0, 1],             // 4 version
        &[0x01, 0x02, 0x03, 0x04], // 8 seq
        &[0x0D],                   // 12 status: ready | system ready | in motion
        &[0x02],                   // 13 read-io type
        &[0x00, 0x10],             // 14 read-io index
        &[0x00, 0xFF],             // 16 read-io mask
        &[0x00, 0xA5],             // 18 read-io value
        &[0x00, 0x00, 0x0B, 0xB8], // 20 timestamp 3000 ms
        &F1, &FM2, &FH, &F180, &FM90, &F0, &F0, &F0, &F0, // 24 X Y Z W P R E1-E3
        &F10, &FQ, &F0, &F0, &F0, &F0, &F0, &F0, &F0,     // 60 J1-J9
        &F15, &F0, &F0, &F0, &F0, &F0, &F0, &F0, &F0,     // 96 motor currents
    ])
}

fn status_value() -> Status {
    Status {
        seq: 0x0102_0304,
        flags: StatusFlags(0x0D),
        read_io: Io {
            kind: 2,
            index: 0x10,
            mask: 0xFF,
        },
        read_io_value: 0xA5,
        timestamp_ms: 3000,
        cartesian: [1.0, -2.0, 0.5, 180.0, -90.0, 0.0, 0.0, 0.0, 0.0],
        joints_deg: [10.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        motor_current: [1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    }
}

#[rustfmt::skip]
fn command_bytes() -> Vec<u8> {
    cat(&[
        &[0, 0, 0, 1],       // 0 type: command
        &[0, 0, 0, 1],       // 4 version
        &[0, 0, 0, 0x2A],    // 8 seq 42
        &[1],                // 12 last data
        &[0],                // 13 read-io type
        &[0, 0],             // 14 read-io index
        &[0, 0],             // 16 read-io mask
        &[1],                // 18 data style: joint
        &[2],                // 19 write-io type
        &[0, 5],             // 20 write-io index
        &[0, 1],             // 22 write-io mask
        &[0, 1],             // 24 write-io value
        &[0, 0],             // 26 unused
        &F10, &FM2, &FH, &F0, &F0, &F0, &F0, &F0, &F0, // 28 target
    ])
}

fn command_value() -> Command {
    Command {
        seq: 42,
        last: true,
        read_io: Io::default(),
        style: DataStyle::Joint,
        write_io: Io {
            kind: 2,
            index: 5,
            mask: 1,
        },
        write_io_value: 1,
        target: [10.0, -2.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    }
}

#[rustfmt::skip]
fn table_bytes() -> Vec<u8> {
    let f370 = [0x43u8, 0xB9, 0x00, 0x00]; // 370.0
    let f300 = [0x43u8, 0x96, 0x00, 0x00]; // 300.0
    cat(&[
        &[0, 0, 0, 3],          // type: limit table
        &[0, 0, 0, 1],          // version
        &[0, 0, 0, 1],          // axis 1
        &[0, 0, 0, 0],          // kind: velocity
        &[0, 0, 0x07, 0xD0],    // vmax 2000 mm/s
        &[0, 0, 0, 8],          // interval 8 ms
        &f370.repeat(20),       // no payload
        &f300.repeat(20),       // full payload
    ])
}

#[test]
fn status_matches_the_reference_layout() {
    let bytes = status_bytes();
    assert_eq!(bytes.len(), 132);
    assert_eq!(
        FromRobot::decode(&bytes),
        Ok(FromRobot::Status(status_value()))
    );
    assert_eq!(
        FromRobot::Status(status_value()).encode().as_bytes(),
        &bytes[..]
    );
}

#[test]
fn command_matches_the_reference_layout() {
    let bytes = command_bytes();
    assert_eq!(bytes.len(), 64);
    assert_eq!(
        ToRobot::decode(&bytes),
        Ok(ToRobot::Command(command_value()))
    );
    assert_eq!(
        ToRobot::Command(command_value()).encode().as_bytes(),
        &bytes[..]
    );
}

#[test]
fn start_stop_and_queries_match_the_reference_layout() {
    let cases: [(&[u8], ToRobot); 5] = [
        (&[0, 0, 0, 0, 0, 0, 0, 1], ToRobot::Start),
        (&[0, 0, 0, 2, 0, 0, 0, 1], ToRobot::Stop),
        (&[0, 0, 0, 6, 0, 0, 0, 1], ToRobot::VersionRequest),
        (&[0, 0, 0, 4, 0, 0, 0, 1], ToRobot::PositionRequest),
        (
            &[0, 0, 0, 3, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 2],
            ToRobot::LimitRequest(LimitRequest {
                axis: 2,
                kind: LimitKind::Jerk,
            }),
        ),
    ];
    for (bytes, packet) in cases {
        assert_eq!(ToRobot::decode(bytes), Ok(packet));
        assert_eq!(packet.encode().as_bytes(), bytes);
    }
    // fanuc_ucl asks for version 3 in its start and version query; the controller answers
    // with the version it speaks.
    assert_eq!(
        ToRobot::decode(&[0, 0, 0, 0, 0, 0, 0, 3]),
        Ok(ToRobot::Start)
    );
    assert_eq!(
        ToRobot::decode(&[0, 0, 0, 6, 0, 0, 0, 3]),
        Ok(ToRobot::VersionRequest)
    );
    assert_eq!(
        FromRobot::decode(&[0, 0, 0, 6, 0, 0, 0, 3]),
        Ok(FromRobot::Version(3))
    );
    // A command of version 2 is another layout.
    assert_eq!(
        ToRobot::decode(&[0, 0, 0, 4, 0, 0, 0, 2]),
        Err(WireError::UnsupportedVersion { version: 2 })
    );
}

#[test]
fn limit_table_version_and_position_replies_match_the_reference_layout() {
    let table = LimitTable {
        axis: 1,
        kind: LimitKind::Velocity,
        vmax_mm_s: 2000,
        interval_ms: 8,
        no_payload: [370.0; TABLE_LEN],
        full_payload: [300.0; TABLE_LEN],
    };
    let bytes = table_bytes();
    assert_eq!(bytes.len(), 184);
    assert_eq!(FromRobot::decode(&bytes), Ok(FromRobot::LimitTable(table)));
    assert_eq!(FromRobot::LimitTable(table).encode().as_bytes(), &bytes[..]);

    let version: &[u8] = &[0, 0, 0, 6, 0, 0, 0, 1];
    assert_eq!(FromRobot::decode(version), Ok(FromRobot::Version(1)));
    assert_eq!(FromRobot::Version(1).encode().as_bytes(), version);

    #[rustfmt::skip]
    let position = cat(&[
        &[0, 0, 0, 4],
        &[0, 0, 0, 1],
        &[0, 0, 0x0B, 0xB8],
        &F1, &FM2, &FH, &F180, &FM90, &F0, &F0, &F0, &F0,
        &F10, &FQ, &F0, &F0, &F0, &F0, &F0, &F0, &F0,
    ]);
    assert_eq!(position.len(), 84);
    let value = CommandPosition {
        timestamp_ms: 3000,
        cartesian: [1.0, -2.0, 0.5, 180.0, -90.0, 0.0, 0.0, 0.0, 0.0],
        joints_deg: [10.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    };
    assert_eq!(FromRobot::decode(&position), Ok(FromRobot::Position(value)));
    assert_eq!(
        FromRobot::Position(value).encode().as_bytes(),
        &position[..]
    );
}

#[test]
fn bad_datagrams_are_typed_errors() {
    let status = status_bytes();
    assert_eq!(
        FromRobot::decode(&status[..5]),
        Err(WireError::TooShort { len: 5 })
    );
    assert_eq!(
        FromRobot::decode(&status[..131]),
        Err(WireError::WrongLength {
            kind: 0,
            expected: 132,
            got: 131
        })
    );
    assert_eq!(
        FromRobot::decode(&[0, 0, 0, 9, 0, 0, 0, 1]),
        Err(WireError::UnknownType { kind: 9 })
    );
    // A PC-bound decoder does not read a command, nor a robot-bound one a status.
    assert_eq!(
        FromRobot::decode(&command_bytes()),
        Err(WireError::UnknownType { kind: 1 })
    );
    assert!(matches!(
        ToRobot::decode(&status),
        Err(WireError::WrongLength { .. })
    ));

    let mut v2 = command_bytes();
    v2[7] = 2;
    assert_eq!(
        ToRobot::decode(&v2),
        Err(WireError::UnsupportedVersion { version: 2 })
    );
    let mut style = command_bytes();
    style[18] = 7;
    assert_eq!(
        ToRobot::decode(&style),
        Err(WireError::BadField {
            field: "data style",
            value: 7
        })
    );
    let mut nan = command_bytes();
    nan[28..32].copy_from_slice(&[0x7F, 0xC0, 0, 0]);
    assert_eq!(
        ToRobot::decode(&nan),
        Err(WireError::NonFinite { field: "target" })
    );
    let axis: &[u8] = &[0, 0, 0, 3, 0, 0, 0, 1, 0, 0, 0, 10, 0, 0, 0, 0];
    assert_eq!(
        ToRobot::decode(axis),
        Err(WireError::BadField {
            field: "axis",
            value: 10
        })
    );
}

#[test]
fn no_prefix_or_corruption_panics() {
    for bytes in [status_bytes(), command_bytes(), table_bytes()] {
        for n in 0..=bytes.len() {
            let _ = FromRobot::decode(&bytes[..n]);
            let _ = ToRobot::decode(&bytes[..n]);
        }
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0xFF;
            let _ = FromRobot::decode(&b);
            let _ = ToRobot::decode(&b);
        }
    }
}

#[test]
fn units_convert_at_the_boundary() {
    let pose = pose_from_wire(&[550.0, 0.0, 475.0, 180.0, -90.0, 0.0, 0.0, 0.0, 0.0]);
    assert!((pose.translation.vector.x - 0.55).abs() < 1e-9);
    // W P R are fixed-axis X, Y, Z rotations: R = Rz(R)·Ry(P)·Rx(W).
    let p = pose_from_wire(&[0.0, 0.0, 0.0, 30.0, 20.0, 10.0, 0.0, 0.0, 0.0]);
    let d = |a: f64| a.to_radians();
    let expected = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), d(10.0))
        * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), d(20.0))
        * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), d(30.0));
    assert!(p.rotation.to_rotation_matrix().angle_to(&expected) < 1e-7);
    let back = pose_to_wire(&p);
    assert!((back[3] - 30.0).abs() < 1e-4 && (back[5] - 10.0).abs() < 1e-4);
    assert_eq!(
        joints_to_wire(&joints_from_wire(&[90.0; 9]))[..6],
        [90.0; 6]
    );
}
