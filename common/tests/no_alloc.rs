//! The episode loop allocates nothing: a counting global allocator around
//! `simulate` on every domain and method, both profiles.
//!
//! `simulate` allocates only around the loop: the outcome it returns (one
//! vector of environments, per environment a vector of robots, per robot its
//! brain-use counts), the team's bodies and the robot's rangefinder angles
//! (4 to 7 allocations, measured), so its count has a small bound that does
//! not grow with the episode's hundreds or thousands of steps: one
//! allocation per step anywhere in the loop breaks it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::evaluate::{build_minds, simulate};
use common::profile::{Corrected, Original, Profile};
use common::sample::sample_genome;
use common::{Domain, Method};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn check<P: Profile>() {
    for &domain in Domain::ALL {
        for &method in Method::ALL {
            let genome = sample_genome(domain, method, 21, 3);
            let mut minds = build_minds::<P>(&genome, domain, method);
            // Warm up: the wall grids are built on first use.
            let _ = simulate::<P, _>(&mut minds, domain, method, false);
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            let envs = simulate::<P, _>(&mut minds, domain, method, false);
            let made = ALLOCATIONS.load(Ordering::Relaxed) - before;
            let robots: usize = envs.iter().map(|e| e.robots.len()).sum();
            let steps: u32 = envs.iter().map(|e| e.steps).sum();
            let bound = 2 * (envs.len() + robots) + 3;
            assert!(
                made <= bound,
                "{domain} {method} {:?}: {made} allocations in {steps} steps (bound {bound})",
                P::KIND
            );
            // Two rooms ends at the first collision; the others run their
            // full 225 to 2425 steps per environment.
            assert!(domain == Domain::TwoRooms || steps as usize > 20 * bound);
        }
    }
}

#[test]
fn the_episode_loop_allocates_nothing() {
    check::<Corrected>();
    check::<Original>();
}
