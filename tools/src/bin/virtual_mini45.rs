//! `virtual-mini45 --interface vcan0`: a virtual ATI Mini45 on a SocketCAN interface,
//! under a constant load (or a slow sine with `--sine`), until interrupted.
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use tools::devices::virtual_mini45::{Mini45Config, VirtualMini45, serve};

#[derive(Parser)]
#[command(about = "A virtual ATI Mini45 (F/T CAN OEM protocol) on a SocketCAN interface")]
struct Args {
    /// SocketCAN interface.
    #[arg(long, default_value = "vcan0")]
    interface: String,
    /// CAN base identifier.
    #[arg(long, default_value_t = 0x20, value_parser = parse_u8)]
    base_id: u8,
    /// Constant load: Fx,Fy,Fz,Mx,My,Mz in N and N·m.
    #[arg(long, value_delimiter = ',', num_args = 6, default_values_t = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0])]
    load: Vec<f64>,
    /// Add a 0.5 Hz sine of this amplitude (N) on Fx.
    #[arg(long, default_value_t = 0.0)]
    sine: f64,
    /// Gauge noise, standard deviation in counts.
    #[arg(long, default_value_t = 2.0)]
    noise: f64,
}

fn parse_u8(s: &str) -> Result<u8, String> {
    let v = if let Some(hex) = s.strip_prefix("0x") {
        u8::from_str_radix(hex, 16)
    } else {
        s.parse()
    };
    v.map_err(|e| e.to_string())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let load: [f64; 6] = std::array::from_fn(|i| args.load.get(i).copied().unwrap_or(0.0));
    let sine = args.sine;
    let source = move |t_us: u64| {
        let mut w = load;
        w[0] += sine * (std::f64::consts::TAU * 0.5 * t_us as f64 * 1e-6).sin();
        w
    };
    let config = Mini45Config {
        base_id: args.base_id,
        noise_counts: args.noise,
        ..Mini45Config::default()
    };
    let Some(sensor) = VirtualMini45::new(config, Box::new(source)) else {
        eprintln!("virtual-mini45: the calibration matrix is singular");
        return std::process::ExitCode::from(2);
    };
    eprintln!(
        "virtual Mini45 on {} at base id {:#04x}",
        args.interface, args.base_id
    );
    match serve(sensor, &args.interface, Arc::new(AtomicBool::new(false))) {
        Ok(_) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("virtual-mini45: {}: {e}", args.interface);
            std::process::ExitCode::from(2)
        }
    }
}
