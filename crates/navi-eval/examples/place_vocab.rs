//! Regenerates the shipped `bow-orb` vocabulary from train-scene renders:
//! `cargo run --release -p navi-eval --example place_vocab [out-path]`.

fn main() -> anyhow::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../services/place/assets/bow_orb_v1.bin"
        )
        .into()
    });
    let vocab = navi_eval::place::vocabulary_from_train()?;
    std::fs::write(&out, vocab.to_bytes())?;
    println!("wrote {} words to {out}", vocab.words.len());
    Ok(())
}
