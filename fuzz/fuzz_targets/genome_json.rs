//! Genome JSON parsing and validation: any text either parses into a genome
//! that validates, round-trips through its JSON and decodes into brains for
//! every method it fits, or is refused with an error. Never a panic.
#![no_main]

use common::genome::{Genome, GenomeLimits};
use common::profile::Original;
use common::{Domain, Method};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(g) = Genome::from_json(text, &GenomeLimits::default()) else { return };
    let again = Genome::from_json(&g.to_json(), &GenomeLimits::default())
        .expect("a genome's own JSON parses");
    assert_eq!(again.to_json(), g.to_json(), "the JSON round trip is stable");
    for &domain in Domain::ALL {
        for &method in Method::ALL {
            if g.validate_for(domain, method).is_ok() {
                // Decoding only (no episode): the CPPN queries and the substrates.
                let minds = common::evaluate::build_minds::<Original>(&g, domain, method);
                assert_eq!(minds.len(), domain.robots());
            }
        }
    }
});
