//! Decoding of every Work message: arbitrary bytes as a WorkerMessage (what
//! the master reads) and as a MasterMessage (what a worker reads), and for a
//! decoded Assign, every genome through the worker's wire-genome check.
//! Never a panic.
#![no_main]

use common::genome::GenomeLimits;
use proto::v1;
use libfuzzer_sys::fuzz_target;
use prost::Message;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = v1::WorkerMessage::decode(data) {
        let _ = m.encode_to_vec();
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
