//! What authentication costs per frame: encode (with its HMAC-SHA256 tag)
//! and decode (tag checked first) of a small and a large peer message.
//!
//! `cargo bench -p proto --bench codec`

use criterion::{Criterion, criterion_group, criterion_main};
use proto::{Body, Envelope, FleetKey, LastVisitVec, MAX_ENCODED_LEN, Message, decode, encode};
use std::hint::black_box;

fn messages() -> [(&'static str, Message); 2] {
    let envelope = Envelope {
        fleet: 1,
        sender: 3,
        boot: 2,
        seq: 1000,
        time_s: 1234.5,
    };
    [
        (
            "visit",
            Message {
                envelope,
                body: Body::Visit {
                    node: 17,
                    time_s: 1234.0,
                },
            },
        ),
        (
            "digest_40_nodes",
            Message {
                envelope,
                body: Body::BeliefDigest {
                    first: 0,
                    last_visit_s: (0..40)
                        .map(|u| 1000.0 + f64::from(u))
                        .collect::<LastVisitVec>(),
                },
            },
        ),
    ]
}

fn bench(c: &mut Criterion) {
    let key = FleetKey::new(&[0x42; 32]).unwrap();
    let mut buf = [0u8; MAX_ENCODED_LEN];
    for (name, msg) in messages() {
        c.bench_function(&format!("encode_{name}"), |b| {
            b.iter(|| encode(black_box(&msg), &key, &mut buf).map(|f| f.len()))
        });
        let len = encode(&msg, &key, &mut buf).unwrap().len();
        let frame = buf[..len].to_vec();
        c.bench_function(&format!("decode_{name}"), |b| {
            b.iter(|| decode(black_box(&frame), &key))
        });
        let mut forged = frame.clone();
        forged[len - 1] ^= 1;
        c.bench_function(&format!("refuse_forged_{name}"), |b| {
            b.iter(|| decode(black_box(&forged), &key))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
