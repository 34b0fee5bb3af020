#![no_main]
//! libFuzzer target: AI-deck UART captures (corpus: fuzz/corpus/uart).
frontnet_fuzz::target!(frontnet_fuzz::Format::Uart);
