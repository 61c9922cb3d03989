//! Virtual ODrive nodes on the in-process bus, all in virtual time.
use omnidrive_sim::can::{CanBus, Faults, InProcBus, OdriveConfig, OdriveRig, VirtualOdrive};
use omnidrive_wheel_control::cansimple::{
    self, AXIS_ERROR_ESTOP_REQUESTED, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AxisState, Message, NodeId,
};
use omnidrive_wheel_control::protocol::CanFrame;

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

fn frame(n: u8, m: Message) -> CanFrame {
    cansimple::encode(node(n), &m).unwrap()
}

/// Runs one axis for `until_us` in 1 ms ticks, feeding it `Set_Input_Vel(vel)` every
/// `feed_every_us` (0 = never), collecting what it sends.
fn run(
    ax: &mut VirtualOdrive,
    from_us: u64,
    until_us: u64,
    feed_every_us: u64,
    vel: f32,
    sent: &mut Vec<(u64, CanFrame)>,
) {
    let mut t = from_us;
    while t < until_us {
        t += 1_000;
        ax.advance(t, &mut |f| sent.push((t, f)));
        if feed_every_us > 0 && t % feed_every_us == 0 {
            ax.handle(
                &frame(
                    ax.node().get(),
                    Message::SetInputVel {
                        vel,
                        torque_ff: 0.0,
                    },
                ),
                &mut |f| sent.push((t, f)),
            );
        }
    }
}

fn arm(ax: &mut VirtualOdrive) {
    ax.handle(
        &frame(
            ax.node().get(),
            Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL),
        ),
        &mut |_| {},
    );
}

#[test]
fn follows_setpoint_with_lag_and_accel_limit() {
    let mut cfg = OdriveConfig::new(node(1));
    cfg.time_constant_s = 0.05;
    cfg.accel_limit = 40.0;
    let mut ax = VirtualOdrive::new(cfg, 0).unwrap();
    arm(&mut ax);
    let mut sent = Vec::new();
    run(&mut ax, 0, 100_000, 10_000, 10.0, &mut sent);
    // accel-limited for the first part: after 100 ms at most 40·0.1 = 4 rev/s
    assert!(
        ax.velocity() <= 4.0 + 1e-3 && ax.velocity() > 3.0,
        "{}",
        ax.velocity()
    );
    run(&mut ax, 100_000, 1_000_000, 10_000, 10.0, &mut sent);
    assert!((ax.velocity() - 10.0).abs() < 0.01, "{}", ax.velocity());
    // position is the integral: well over a few revolutions by now
    assert!(ax.position() > 7.0);
}

#[test]
fn heartbeat_rate_within_5_percent_in_virtual_time() {
    let mut cfg = OdriveConfig::new(node(2));
    cfg.heartbeat_period_us = 20_000; // 50 Hz
    cfg.encoder_period_us = 0;
    let mut ax = VirtualOdrive::new(cfg, 0).unwrap();
    let mut sent = Vec::new();
    run(&mut ax, 0, 10_000_000, 0, 0.0, &mut sent);
    let hb: Vec<u64> = sent
        .iter()
        .filter(|(_, f)| matches!(cansimple::decode(f), Ok((_, Message::Heartbeat(_)))))
        .map(|(t, _)| *t)
        .collect();
    let rate = (hb.len() - 1) as f64 / ((hb[hb.len() - 1] - hb[0]) as f64 * 1e-6);
    assert!((rate - 50.0).abs() <= 2.5, "heartbeat rate {rate} Hz");
    assert_eq!(hb.len(), 500);
    // node 2, IDLE, no error → the DESIGN.md vector shape: id 0x041, state byte 1
    let f = &sent[0].1;
    use embedded_can::Frame;
    assert_eq!(f.data()[4], 1);
}

#[test]
fn watchdog_trips_after_timeout_and_recovers_only_after_clear_and_closed_loop() {
    let mut cfg = OdriveConfig::new(node(0));
    cfg.watchdog_timeout_us = 50_000;
    let mut ax = VirtualOdrive::new(cfg, 0).unwrap();
    arm(&mut ax);
    let mut sent = Vec::new();
    // fed every 10 ms for 200 ms: no trip
    run(&mut ax, 0, 200_000, 10_000, 2.0, &mut sent);
    assert_eq!(ax.state(), AxisState::CLOSED_LOOP_CONTROL);
    // starve it: trips 50 ms after the last feed (within one physics step)
    let mut t = 200_000;
    while ax.state() == AxisState::CLOSED_LOOP_CONTROL {
        t += 1_000;
        ax.advance(t, &mut |_| {});
    }
    assert!((250_000..=252_000).contains(&t), "tripped at {t} µs");
    assert_eq!(ax.axis_error(), AXIS_ERROR_WATCHDOG_TIMER_EXPIRED);
    assert_eq!(ax.state(), AxisState::IDLE);
    // re-arming without clearing is refused
    arm(&mut ax);
    assert_eq!(ax.state(), AxisState::IDLE);
    // clearing alone does not re-arm
    ax.handle(
        &frame(0, Message::ClearErrors { identify: false }),
        &mut |_| {},
    );
    assert_eq!(ax.axis_error(), 0);
    assert_eq!(ax.state(), AxisState::IDLE);
    arm(&mut ax);
    assert_eq!(ax.state(), AxisState::CLOSED_LOOP_CONTROL);
    // the wheel coasts while idle and then follows again
    run(&mut ax, t, t + 500_000, 10_000, 2.0, &mut sent);
    assert!((ax.velocity() - 2.0).abs() < 0.01);
}

#[test]
fn estop_latches_error_until_cleared() {
    let mut ax = VirtualOdrive::new(OdriveConfig::new(node(1)), 0).unwrap();
    arm(&mut ax);
    let mut sent = Vec::new();
    run(&mut ax, 0, 300_000, 10_000, 5.0, &mut sent);
    ax.handle(&frame(1, Message::Estop), &mut |_| {});
    assert_eq!(ax.state(), AxisState::IDLE);
    assert_eq!(ax.axis_error(), AXIS_ERROR_ESTOP_REQUESTED);
    run(&mut ax, 300_000, 800_000, 0, 0.0, &mut sent);
    assert!(
        ax.velocity().abs() < 0.01,
        "coasted to rest: {}",
        ax.velocity()
    );
    // the heartbeat reports the error
    let last_hb = sent
        .iter()
        .rev()
        .find_map(|(_, f)| match cansimple::decode(f) {
            Ok((_, Message::Heartbeat(h))) => Some(h),
            _ => None,
        })
        .unwrap();
    assert_eq!(last_hb.axis_error, AXIS_ERROR_ESTOP_REQUESTED);
    // Get_Error answers with the same bits
    let mut reply = Vec::new();
    ax.handle(&frame(1, Message::GetErrorRequest), &mut |f| reply.push(f));
    assert!(matches!(
        cansimple::decode(&reply[0]),
        Ok((
            _,
            Message::Error {
                active_errors: AXIS_ERROR_ESTOP_REQUESTED,
                ..
            }
        ))
    ));
}

#[test]
fn faults_silent_drop_corrupt_axis_error() {
    let mut cfg = OdriveConfig::new(node(3));
    cfg.encoder_period_us = 0;
    let mut ax = VirtualOdrive::new(cfg, 0).unwrap();
    ax.set_faults(Faults {
        silent: true,
        ..Faults::default()
    });
    let mut sent = Vec::new();
    run(&mut ax, 0, 1_000_000, 0, 0.0, &mut sent);
    assert!(sent.is_empty());
    ax.set_faults(Faults {
        drop_tx_every: 2,
        ..Faults::default()
    });
    run(&mut ax, 1_000_000, 2_000_000, 0, 0.0, &mut sent);
    assert_eq!(sent.len(), 5, "10 heartbeats, every 2nd dropped");
    sent.clear();
    ax.set_faults(Faults {
        corrupt_tx_every: 1,
        ..Faults::default()
    });
    run(&mut ax, 2_000_000, 2_100_000, 0, 0.0, &mut sent);
    use embedded_can::Frame;
    assert_eq!(
        sent[0].1.data()[0],
        1,
        "axis error byte 0 flipped from 0 to 1"
    );
    // dropped rx: with every frame dropped, arming never happens
    ax.set_faults(Faults {
        drop_rx_every: 1,
        ..Faults::default()
    });
    arm(&mut ax);
    assert_eq!(ax.state(), AxisState::IDLE);
    ax.set_faults(Faults::default());
    arm(&mut ax);
    assert_eq!(ax.state(), AxisState::CLOSED_LOOP_CONTROL);
    ax.inject_axis_error(0x0000_0800);
    assert_eq!(ax.state(), AxisState::IDLE);
    assert_eq!(ax.axis_error(), 0x800);
    // frames for other nodes and garbage are ignored / counted
    let before = ax.stats();
    ax.handle(&frame(4, Message::Estop), &mut |_| {});
    assert_eq!(ax.stats().rx, before.rx);
    let bad = CanFrame::new(embedded_can::StandardId::new(0x06D).unwrap(), &[1, 2]).unwrap(); // Set_Input_Vel, DLC 2
    ax.handle(&bad, &mut |_| {});
    assert_eq!(ax.stats().rejected, before.rejected + 1);
}

#[test]
fn rig_on_in_process_bus_answers_master() {
    let bus = InProcBus::new();
    let mut master = bus.endpoint();
    let nodes = [node(0), node(1), node(2)];
    let mut rig = OdriveRig::new(bus.endpoint(), &nodes, OdriveConfig::new(node(0)), 0).unwrap();
    for n in 0..3 {
        master
            .send(&frame(
                n,
                Message::SetAxisState(AxisState::CLOSED_LOOP_CONTROL),
            ))
            .unwrap();
    }
    let mut hb = [0u32; 3];
    for tick in 1..=1000u64 {
        let t = tick * 1_000;
        if tick % 10 == 0 {
            for n in 0..3u8 {
                master
                    .send(&frame(
                        n,
                        Message::SetInputVel {
                            vel: 1.0 + n as f32,
                            torque_ff: 0.0,
                        },
                    ))
                    .unwrap();
            }
        }
        rig.poll(t).unwrap();
        while let Some(f) = master.recv().unwrap() {
            if let Ok((nd, Message::Heartbeat(h))) = cansimple::decode(&f) {
                assert_eq!(h.axis_error, 0);
                hb[nd.get() as usize] += 1;
            }
        }
    }
    assert_eq!(hb, [10, 10, 10]);
    let v = rig.velocities();
    for (i, vi) in v.iter().enumerate() {
        assert!((vi - (1.0 + i as f32)).abs() < 0.01, "{v:?}");
    }
}

#[test]
fn bad_config_is_typed_error() {
    let mut c = OdriveConfig::new(node(0));
    c.heartbeat_period_us = 10;
    assert!(matches!(
        VirtualOdrive::new(c, 0),
        Err(omnidrive_sim::SimError::OutOfRange { .. })
    ));
    let mut c = OdriveConfig::new(node(0));
    c.time_constant_s = f32::NAN;
    assert!(VirtualOdrive::new(c, 0).is_err());
}
