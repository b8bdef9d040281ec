//! The AFL++ entry point: `tidyarm-fuzz-afl TARGET`, run by `afl-fuzz` (scripts/fuzz) in
//! persistent mode with the test case in shared memory.

#[global_allocator]
static ALLOC: fri_servo::alloc_count::CountingAlloc = fri_servo::alloc_count::CountingAlloc;

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    if name == "--version" || name == "-V" {
        println!(
            "tidyarm-fuzz-afl {}",
            shared_types::provenance::VERSION_LINE
        );
        return;
    }
    let Some(target) = tidyarm_fuzz::target(&name) else {
        let names: Vec<_> = tidyarm_fuzz::TARGETS.iter().map(|t| t.name).collect();
        eprintln!(
            "usage: tidyarm-fuzz-afl TARGET (one of {})",
            names.join(", ")
        );
        std::process::exit(2);
    };
    let run = target.run;
    afl::fuzz!(|data: &[u8]| run(data));
}
