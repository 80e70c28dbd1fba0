//! The model graph's contract as the ONNX file states it: [`meta`] reads a Fish2Mesh
//! graph's metadata, learned EPE table and ids without building the graph (translate
//! time and start-up). Loading and running the graph in tract is [`crate::infer`].

pub mod meta;
