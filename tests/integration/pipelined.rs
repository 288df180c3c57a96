//! Pipelined runs (`Session::start` / `finish`): two sessions of one model with their runs
//! interleaved give exactly what one session's plain runs give, and misuse is an error.

use depthc::testing::{gpu, with_timeout, Rng};
use depthc::{models, Session, Tensor};

#[test]
fn interleaved_started_runs_match_plain_runs_and_misuse_is_refused() {
    with_timeout(300, || {
        let ctx = gpu();
        let model = models::resolve(&ctx, models::DEFAULT_MODEL).unwrap();
        let (h, w) = (37, 61);
        let mut rng = Rng::new(7);
        let frames: Vec<Tensor> = (0..5)
            .map(|_| {
                let data = (0..h * w)
                    .map(|_| {
                        let v = rng.vec(2, 0.0, 1.0);
                        if v[0] < 0.06 {
                            1.0 + 79.0 * v[1]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                Tensor::new(vec![1, 1, h, w], data).unwrap()
            })
            .collect();
        let mut plain = Session::for_size(&model, 1, h, w).unwrap();
        let want: Vec<Vec<(String, Tensor)>> = frames
            .iter()
            .map(|f| plain.run(&[("sparse_depth", f)]).unwrap())
            .collect();
        let mut pair = [
            Session::for_size(&model, 1, h, w).unwrap(),
            Session::for_size(&model, 1, h, w).unwrap(),
        ];
        // Frame i starts before frame i - 1 finishes, alternating sessions.
        let mut got = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            pair[i % 2].start_tensors(&[("sparse_depth", f)]).unwrap();
            if i > 0 {
                got.push(pair[(i - 1) % 2].finish().unwrap());
            }
        }
        got.push(pair[(frames.len() - 1) % 2].finish().unwrap());
        assert_eq!(got.len(), want.len());
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            for ((gn, gt), (wn, wt)) in g.iter().zip(w) {
                assert_eq!(gn, wn);
                assert!(gt.data == wt.data, "frame {i} output {gn} differs");
            }
        }
        // The frames differ, so equal outputs are not an accident of one input.
        assert!(want[0][0].1.data != want[1][0].1.data);

        let s = &mut pair[0];
        let e = s.finish().unwrap_err().to_string();
        assert!(e.contains("no run of this session was started"), "{e}");
        s.start_tensors(&[("sparse_depth", &frames[0])]).unwrap();
        let e = s
            .start_tensors(&[("sparse_depth", &frames[1])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("has a started run"), "{e}");
        let e = s
            .run(&[("sparse_depth", &frames[1])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("has a started run"), "{e}");
        // The started run is still there to finish, and the session runs normally after.
        assert!(s.finish().unwrap()[0].1.data == want[0][0].1.data);
        assert!(s.run(&[("sparse_depth", &frames[1])]).unwrap()[0].1.data == want[1][0].1.data);
        // A bad input fails the start and leaves nothing in flight.
        let bad = Tensor::new(vec![1, 1, h, w], vec![f32::NAN; h * w]).unwrap();
        assert!(s.start_tensors(&[("sparse_depth", &bad)]).is_err());
        assert!(s.finish().is_err());
    });
}
