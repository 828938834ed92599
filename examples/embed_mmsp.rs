//! Embedding the two MMSP halves in an application's own loops.
//!
//! A real app runs the device half in its haptic-device callback and the VE half in the
//! physics engine on another machine; here both run in one loop with the network replaced by
//! two `DelayChannel`s (τ1 = 100 ms, τ2 = 50 ms) so the example is self-contained.
//!
//! Run: `cargo run --release --example embed_mmsp`

use steadyhand::channel::DelayChannel;
use steadyhand::{
    DeviceHalf, EnvironmentHalf, MassDamper, MassDamperParams, MmspDeviceHalf, MmspEnvironmentHalf,
    Scenario, Vector, VirtualEnvironment,
};

fn main() -> Result<(), steadyhand::ParamError> {
    let dt = 0.001;
    let scenario = Scenario::preset("fig4")?; // reuse its wall and coupling
    let params = scenario.compensator_params(); // M̂ = 0.2 kg, B̂ = 3 N·s/m, α = 1
    // Stand-in for the real device: the same mass-damper the model describes.
    let mut device = MassDamper::<1>::new(MassDamperParams::new(0.2, 3.0)?, dt)?;
    let mut device_half = MmspDeviceHalf::<1>::new(&params, dt)?;
    let mut ve_half = MmspEnvironmentHalf::<1>::new(&params, dt)?;
    let mut ve = VirtualEnvironment::<1>::new(&scenario.environment, dt)?;
    let (mut to_ve, mut to_device) = (DelayChannel::new(dt, 0.1)?, DelayChannel::new(dt, 0.05)?);

    let mut peak_force = 0.0f64;
    for k in 0..5_000u64 {
        // Device side, once per haptic tick: read x_m, ẋ_m; render −F_e(t − τ2); send x_h.
        let cmd = device_half.step(&device.x, &device.v, to_device.receive(k));
        let f_h = Vector::<1>::new(1.0); // the operator pushes with 1 N
        device.step(&(f_h - cmd.f_e_recv));
        to_ve.send(k, 0.1, cmd.sample);

        // VE side, once per physics tick: x_mr = x_h(t − τ1) − x_s; F_e back.
        let (x_mr, v_mr) = ve_half.reference(to_ve.receive(k));
        let f_e = ve.step(&x_mr, &v_mr);
        to_device.send(k, 0.05, ve_half.feedback(&f_e));
        peak_force = peak_force.max(f_e[0].abs());
    }
    println!("probe at {:.4} m (wall at 0.20 m), F_e peak {peak_force:.3} N", ve.x_e[0]);
    Ok(())
}
