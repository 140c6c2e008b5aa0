//! The mock robot as the conductor of the lockstep clock, against a scripted FRI client over
//! loopback UDP: simulated time waits for the client, whatever the wall clock does, and two runs
//! are the same bit for bit.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lbrgrasp_hil::robot::lockstep::{LockstepClock, Phase};
use lbrgrasp_hil::robot::{MockFriConfig, MockRobot};
use lbrgrasp_shared::fri::{self, Command, SessionState};
use lbrgrasp_shared::lockstep::LOCKSTEP_EPOCH_NS;

/// What one run leaves: every datagram the client got, and what a participant saw every 5 ms.
#[derive(Debug, PartialEq)]
struct Run {
    datagrams: Vec<Vec<u8>>,
    seen: Vec<(u64, [f64; 7], SessionState)>,
    last: SessionState,
    abort: Option<lbrgrasp_hil::robot::AbortReason>,
    commanding_aborts: u64,
    stalls: u64,
}

/// A client that answers every datagram after a wall-clock delay that varies from 0 to 3 ms
/// (and once, 300 ms): in real time such a client loses the session; in lockstep it only makes
/// the run slower. In COMMANDING_ACTIVE it sends 0.5 mN·m on A7 (the bare wrist has only its link inertia).
fn client(sock: UdpSocket, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<Vec<u8>>> {
    std::thread::spawn(move || {
        sock.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 2048];
        let mut out = [0u8; fri::MAX_DATAGRAM_LEN];
        let mut seq = 0u32;
        while !stop.load(Ordering::Relaxed) {
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                continue;
            };
            got.push(buf[..n].to_vec());
            let m = fri::decode_monitoring(&buf[..n]).unwrap();
            let pause = if got.len() == 700 {
                300_000
            } else {
                (got.len() as u64 * 7919) % 3000
            };
            std::thread::sleep(Duration::from_micros(pause));
            let mut c = Command::header_only(seq, m.sequence_counter);
            seq += 1;
            if let Some(ipo) = m.ipo_position {
                c.joint_position = Some(if m.session_state == SessionState::CommandingActive {
                    m.measured_position.unwrap()
                } else {
                    ipo
                });
                let tau7 = if m.session_state == SessionState::CommandingActive {
                    0.0005
                } else {
                    0.0
                };
                c.joint_torque = Some([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, tau7]);
            }
            let len = fri::encode_command(&c, &mut out).unwrap();
            sock.send_to(&out[..len], from).unwrap();
        }
        got
    })
}

fn run_once() -> Run {
    let client_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut cfg = MockFriConfig {
        listen: "127.0.0.1:0".into(),
        client: client_sock.local_addr().unwrap().to_string(),
        ..MockFriConfig::default()
    };
    cfg.session.auto_overlay_after_ms = Some(0);
    let clock = LockstepClock::new();
    let robot =
        MockRobot::spawn_lockstep(cfg, Some(Duration::from_millis(1200)), Arc::clone(&clock))
            .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let c = client(client_sock, Arc::clone(&stop));
    // A participant every 5 ms of simulated time reads the robot's state.
    let member = clock.join("probe", Phase::BeforeSend, 0);
    let seen = Arc::new(Mutex::new(Vec::new()));
    let robot = Arc::new(robot);
    let (s2, r2) = (Arc::clone(&seen), Arc::clone(&robot));
    let probe = std::thread::spawn(move || {
        while let Some(t) = member.wait_turn() {
            let st = r2.state();
            assert_eq!(
                st.sim_time_ns, t,
                "the participant sees the state of its cycle"
            );
            s2.lock().unwrap().push((t, st.q, st.session));
            member.done(t + 5_000_000);
        }
    });
    clock.open();
    // Simulated time stands still while the client withholds its 700th reply (300 ms).
    let (_, reached) = robot.wait_for(Duration::from_secs(120), |s| s.sim_time_ns >= 699_000_000);
    assert!(reached);
    std::thread::sleep(Duration::from_millis(50));
    let t_a = clock.now_ns();
    std::thread::sleep(Duration::from_millis(100));
    let t_b = clock.now_ns();
    assert!(
        t_b - t_a <= 1_000_000,
        "time moved by {} ns during a withheld reply",
        t_b - t_a
    );
    let (end, finished) = robot.wait_for(Duration::from_secs(120), |_| false);
    assert!(robot.is_finished() || finished);
    stop.store(true, Ordering::Relaxed);
    let datagrams = c.join().unwrap();
    probe.join().unwrap();
    let seen = seen.lock().unwrap().clone();
    Run {
        datagrams,
        seen,
        last: end.session,
        abort: end.last_abort,
        commanding_aborts: end.counters.commanding_aborts,
        stalls: robot.lockstep_stalls(),
    }
}

#[test]
fn simulated_time_waits_for_the_client_and_two_runs_are_identical() {
    let a = run_once();
    assert_eq!(
        a.last,
        SessionState::CommandingActive,
        "slow replies do not cost the session"
    );
    assert_eq!(a.commanding_aborts, 0);
    assert_eq!(a.stalls, 0);
    // 1200 ms of simulated time: 1200 datagrams, and a turn every 5 ms.
    assert_eq!(a.datagrams.len(), 1200);
    assert_eq!(a.seen.len(), 240);
    // The first stamp is the lockstep epoch plus one period.
    let m = fri::decode_monitoring(&a.datagrams[0]).unwrap();
    assert_eq!(
        m.timestamp.unwrap().as_nanos(),
        LOCKSTEP_EPOCH_NS + 1_000_000
    );
    // A7 moved under the client's torque.
    assert!(a.seen.last().unwrap().1[6] != a.seen[0].1[6]);
    let b = run_once();
    assert!(
        a.datagrams == b.datagrams,
        "the robot sent other bytes in the second run"
    );
    assert_eq!(a.seen, b.seen);
}
