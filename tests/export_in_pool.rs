//! The export from inside a one-thread worker pool: it overlaps writing with labelling,
//! and must not block its only worker waiting for work that worker would have to do.
//! (Its own test binary: it sets up the global pool.)

use std::path::Path;
use std::time::Duration;

use kpa::export::run::{ExportOptions, export_sequences};

#[test]
fn an_export_called_on_the_only_worker_of_the_pool_finishes() {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let sequence = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_sequences/crate-mesh");
    let options = ExportOptions {
        out: Some(dir.path().to_owned()),
        quiet: true,
        every: 10,
        ..ExportOptions::default()
    };
    let (sender, receiver) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        // On the global pool's single worker, as a library user's rayon task would be.
        let results = rayon::scope(|_| export_sequences(std::slice::from_ref(&sequence), &options));
        let _ = sender.send(
            results
                .into_iter()
                .map(|r| r.map(|s| s.labelled))
                .collect::<Vec<_>>(),
        );
    });
    let labelled = receiver
        .recv_timeout(Duration::from_mins(2))
        .expect("the export did not finish: it waits on its own worker");
    assert_eq!(labelled.len(), 1);
    assert_eq!(*labelled[0].as_ref().expect("export"), 5);
}
