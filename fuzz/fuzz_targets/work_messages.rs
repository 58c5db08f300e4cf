//! Decoding of every Work message: arbitrary bytes as a WorkerMessage (the
//! generated type, proto::encoded's, and read_slice, the one-pass reading
//! the master uses: all must refuse the same inputs and read the others to
//! the same fields) and as a MasterMessage (what a worker reads), and for a
//! decoded Assign, every genome through the worker's wire-genome check.
//! Never a panic.
#![no_main]

use common::genome::GenomeLimits;
use proto::encoded::{self, ReadSlice};
use proto::v1;
use libfuzzer_sys::fuzz_target;
use prost::Message;

fuzz_target!(|data: &[u8]| {
    // The master reads through read_slice: a canonical Result in one pass,
    // anything else by prost; the same fields or the same error.
    match (encoded::WorkerMessage::decode(data), encoded::WorkerMessage::read_slice(data)) {
        (Ok(d), Ok(r)) => assert_eq!(
            v1::WorkerMessage::from(d).encode_to_vec(),
            v1::WorkerMessage::from(r).encode_to_vec(),
            "the one-pass reading differs"
        ),
        (Err(d), Err(r)) => assert_eq!(d.to_string(), r.to_string()),
        (d, r) => panic!("only one of decode and read_slice refused: {:?} / {:?}", d.err(), r.err()),
    }
    match (v1::WorkerMessage::decode(data), encoded::WorkerMessage::decode(data)) {
        (Ok(generated), Ok(masters)) => assert_eq!(
            v1::WorkerMessage::from(masters).encode_to_vec(),
            generated.encode_to_vec(),
            "the master reads these bytes differently"
        ),
        (Err(_), Err(_)) => {}
        (g, m) => panic!("only one decoding refused: {:?} / {:?}", g.err(), m.err()),
    }
    if let Ok(v1::MasterMessage {
        body: Some(v1::master_message::Body::Assign(a)),
    }) = v1::MasterMessage::decode(data)
    {
        let Ok(method) = proto::method_from_wire(a.method, "method") else { return };
        let _ = proto::domain_from_wire(a.domain, "domain");
        let _ = proto::profile_from_wire(a.profile, "profile");
        for g in &a.genomes {
            let _ = proto::genome_from_wire(g, method, &GenomeLimits::default());
        }
    }
});
