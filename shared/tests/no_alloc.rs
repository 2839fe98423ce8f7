//! The hot path (GMR evaluation, the admittance step, the tip transform, link encoding
//! and decoding) performs no heap allocation: counted by a wrapping global allocator.
mod alloc_counter;
mod common;

use shared::admittance::{AdmittanceLaw, FeedLaw, TwistLimits};
use shared::frames::{Sensor, Tip, Transform, Wrench};
use shared::gmr::Gmr;
use shared::link::{FrameReader, MAX_FRAME, Message, Reading, Sample, encode};

#[test]
fn hot_path_allocates_nothing() {
    let mut rng = common::rng(3);
    let mixture = common::random_mixture(&mut rng, 15);
    let inputs: Vec<Wrench<Sensor>> = (0..256)
        .map(|_| Wrench::from_array(common::sample_wrench(&mut rng, &mixture).map(|x| x as f32)))
        .collect();
    let gmr = Gmr::<15>::compile(&mixture).unwrap();
    let mut law =
        AdmittanceLaw::new(gmr.clone(), FeedLaw::default(), TwistLimits::default()).unwrap();
    let to_tip = Transform::<Sensor, Tip>::along_z(-0.08);
    let mut reader = FrameReader::new();
    let mut buf = [0u8; MAX_FRAME];

    let (checksum, during) = alloc_counter::allocations_in(|| {
        let mut checksum = 0.0f32;
        for (i, w) in inputs.iter().enumerate() {
            let tip = to_tip.wrench(w);
            checksum += gmr.evaluate(&tip).map_or(0.0, |y| y[0]);
            checksum += law.step(&tip, 0.008).map_or(0.0, |t| t.linear.x);
            let msg = Message::Sample(Sample {
                seq: i as u32,
                time_us: i as u64 * 1000,
                reading: Reading::Wrench(w.to_array()),
                status: Default::default(),
            });
            let n = encode(&msg, &mut buf).unwrap();
            for b in &buf[..n] {
                if let Some(Ok(Message::Sample(s))) = reader.push(*b) {
                    checksum += s.seq as f32 * 0.0;
                }
            }
        }
        checksum
    });
    assert!(checksum.is_finite());
    assert_eq!(during, 0, "allocations on the hot path");
    // The counter is live: an allocation inside it is seen.
    let (probe, seen) = alloc_counter::allocations_in(|| std::hint::black_box(vec![0u8; 16]));
    assert!(seen == 1 && probe.len() == 16, "{seen} allocations seen");
}
