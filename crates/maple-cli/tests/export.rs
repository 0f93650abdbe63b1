//! `maple export` and the TensorBoard file of `maple train`, through the real binary on a tiny
//! random Hopper dataset. (The exported models are run with onnxruntime, and the events read
//! with TensorBoard's own reader, by the Python tests in crates/maple-py/tests/.)

mod common;
use common::{TINY_FLAGS, both, dataset, maple, ok, tmp};

#[test]
fn export_writes_a_model_per_algorithm_and_train_writes_tensorboard_events() {
    let dir = tmp("export", "models");
    let data = dataset(&dir);
    for (algo, inputs) in
        [("maple", "observation,prev_action,hidden"), ("sac-offline", "observation")]
    {
        let run = dir.join(algo);
        ok(&maple()
            .args(["train", "--algo", algo, "--env", "hopper", "--epochs", "2", "--quiet"])
            .arg("--dataset")
            .arg(&data)
            .arg("--out")
            .arg(&run)
            .args(TINY_FLAGS)
            .output()
            .unwrap());
        let events = std::fs::read(run.join("tensorboard/events.out.tfevents.maple")).unwrap();
        // The version record and at least one scalar per column per epoch (2 epochs × 31).
        assert!(events.len() > 2 * 31 * 30, "{} bytes", events.len());
        let model = dir.join(format!("{algo}.onnx"));
        let out = ok(&maple().arg("export").arg(&run).arg("--onnx").arg(&model).output().unwrap());
        assert!(out.contains(&format!("inputs: {inputs}")), "{out}");
        assert!(out.contains("task: hopper") && out.contains("opset: 17"), "{out}");
        let bytes = std::fs::read(&model).unwrap();
        assert_eq!(&bytes[..2], &[0x08, 8], "ModelProto.ir_version = 8 first");
        // Exporting again gives the same bytes.
        ok(&maple()
            .arg("export")
            .arg(&run)
            .arg("--onnx")
            .arg(dir.join("again.onnx"))
            .output()
            .unwrap());
        assert_eq!(std::fs::read(dir.join("again.onnx")).unwrap(), bytes);
    }
    let o =
        maple().arg("export").arg(dir.join("nope")).arg("--onnx").arg(dir.join("x.onnx")).output();
    let o = o.unwrap();
    assert!(!o.status.success());
    assert!(both(&o).contains("no such directory"), "{}", both(&o));
    assert!(!dir.join("x.onnx").exists());
}
