//! No input makes the map reader panic: random bytes, truncations and
//! corruptions of real files all give a map or a typed error.

use firmware_agent::map::{SHIPPED_MAPS, parse_graph, shipped, to_graph_format};
use proptest::prelude::*;

fn shipped_texts() -> Vec<String> {
    SHIPPED_MAPS
        .iter()
        .map(|n| to_graph_format(&shipped(n).unwrap()))
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_graph("random.graph", &bytes);
    }

    #[test]
    fn random_tokens_never_panic(tokens in proptest::collection::vec(
        prop_oneof!["[0-9]{1,3}", "-?[0-9]{1,4}\\.[0-9]{1,3}", "[A-Z]{1,2}", "\n", "1e999", "NaN"], 0..200)) {
        let _ = parse_graph("tokens.graph", tokens.join(" ").as_bytes());
    }

    #[test]
    fn truncated_real_maps_are_errors_not_panics(which in 0..8usize, cut in 0.0..1.0f64) {
        let texts = shipped_texts();
        let text = &texts[which % texts.len()];
        let at = ((text.len() as f64) * cut) as usize;
        let r = parse_graph("cut.graph", &text.as_bytes()[..at]);
        // A cut that loses a whole token must fail, naming a line inside the
        // file; only a cut inside the last number (or in trailing blanks) can
        // still give a map.
        let rest = text[at..].trim_end();
        let inside_last_token = !rest.contains(char::is_whitespace)
            && (rest.is_empty() || text[..at].ends_with(|c: char| !c.is_whitespace()));
        match r {
            Ok(_) => prop_assert!(inside_last_token, "cut at {} of {} parsed", at, text.len()),
            Err(e) => prop_assert!(e.line >= 1 && e.line <= text.lines().count().max(1)),
        }
    }

    #[test]
    fn corrupted_real_maps_never_panic(which in 0..8usize, pos in 0.0..1.0f64, byte in any::<u8>()) {
        let texts = shipped_texts();
        let mut bytes = texts[which % texts.len()].clone().into_bytes();
        let i = ((bytes.len() as f64) * pos) as usize % bytes.len();
        bytes[i] = byte;
        let _ = parse_graph("corrupt.graph", &bytes);
    }
}
