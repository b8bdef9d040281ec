//! Camera frames: the [`FrameHeader`] user header and the openers of `camera/frame`
//! (grabber → planner) and `sim/frame` (robot-sim → grabber), DESIGN.md §4, issue 3 §8.
//!
//! Both services carry a `[u8]` slice (the pixels, row-major, `stride` bytes per row) with a
//! `FrameHeader` user header. QoS: safe overflow (a slow subscriber loses the oldest frames, the
//! publisher never waits), a buffer of 2 frames per subscriber, history 1 (a late subscriber gets
//! the newest frame), static allocation sized for [`MAX_FRAME_BYTES`].
//!
//! ```no_run
//! use shared_types::frame::{FrameHeader, PixelFormat, open_camera_frame, frame_publisher};
//! # fn f(node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>) -> Result<(), Box<dyn std::error::Error>> {
//! let svc = open_camera_frame(node)?;
//! let publisher = frame_publisher(&svc)?;
//! let pixels = vec![0u8; 640 * 480];
//! let mut s = publisher.loan_slice_uninit(pixels.len())?;
//! *s.user_header_mut() = FrameHeader::new(1, 640, 480, PixelFormat::Gray8);
//! s.write_from_slice(&pixels).send()?;
//! # Ok(()) }
//! ```

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

pub use crate::clock::monotonic_ns;
use crate::ipc::{IpcError, retry_open, service_name};

/// `camera/frame`: grabber → planner (and tools).
pub const CAMERA_FRAME: &str = "camera/frame";
/// `sim/frame`: robot-sim → grabber.
pub const SIM_FRAME: &str = "sim/frame";
/// Largest frame the services are sized for: 640×480×3 bytes (BGR8).
pub const MAX_FRAME_BYTES: usize = 640 * 480 * 3;
/// Subscribers `camera/frame` supports (planner, supervisor, recorder, tools, tests).
pub const CAMERA_FRAME_MAX_SUBSCRIBERS: usize = 6;
/// Subscribers `sim/frame` supports (the grabber, a tool or test).
pub const SIM_FRAME_MAX_SUBSCRIBERS: usize = 2;
/// Frames buffered per subscriber before the oldest is overwritten.
pub const FRAME_BUFFER: usize = 2;

/// Pixel layout of a frame (`FrameHeader::pixel_format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PixelFormat {
    /// 8-bit grey, 1 byte per pixel.
    Gray8 = 1,
    /// 8-bit BGR (OpenCV's order), 3 bytes per pixel.
    Bgr8 = 2,
    /// 8-bit RGB, 3 bytes per pixel.
    Rgb8 = 3,
    /// YUYV 4:2:2, 2 bytes per pixel.
    Yuyv = 4,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Bgr8 | PixelFormat::Rgb8 => 3,
            PixelFormat::Yuyv => 2,
        }
    }
    /// From the header's `u32`.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => PixelFormat::Gray8,
            2 => PixelFormat::Bgr8,
            3 => PixelFormat::Rgb8,
            4 => PixelFormat::Yuyv,
            _ => return None,
        })
    }
    /// Lower-case name (`gray8`, `bgr8`, `rgb8`, `yuyv`).
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Gray8 => "gray8",
            PixelFormat::Bgr8 => "bgr8",
            PixelFormat::Rgb8 => "rgb8",
            PixelFormat::Yuyv => "yuyv",
        }
    }
}

/// Where a frame came from (`FrameHeader::source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum FrameSource {
    /// A V4L2/UVC camera through OpenCV.
    V4l2 = 1,
    /// Image files.
    Files = 2,
    /// Rendered by robot-sim.
    Sim = 3,
}

impl FrameSource {
    /// From the header's `u32`.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => FrameSource::V4l2,
            2 => FrameSource::Files,
            3 => FrameSource::Sim,
            _ => return None,
        })
    }
}

/// `FrameHeader::flags`: `q_rad` holds the measured joints at capture.
pub const FRAME_JOINTS_VALID: u32 = 1;
/// `FrameHeader::flags`: `t_base_camera` holds the camera pose at capture.
pub const FRAME_POSE_VALID: u32 = 2;

/// The user header of every frame (serde: how a recording keeps it, every field exactly).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("tidyarm::v1::FrameHeader")]
#[repr(C)]
pub struct FrameHeader {
    /// Sequence number of this publisher (1, 2, …).
    pub seq: u64,
    /// Sequence number at the source (e.g. the `sim/frame` seq a grabber forwarded), else 0.
    pub source_seq: u64,
    /// Robot time at capture (from `RobotState`), ns; 0 when unknown.
    pub capture_robot_time_ns: u64,
    /// Monotonic wall time (CLOCK_MONOTONIC) at capture, ns.
    pub capture_wall_time_ns: u64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Bytes per row.
    pub stride: u32,
    /// [`PixelFormat`] as u32.
    pub pixel_format: u32,
    /// [`FrameSource`] as u32.
    pub source: u32,
    /// [`FRAME_JOINTS_VALID`] | [`FRAME_POSE_VALID`].
    pub flags: u32,
    /// Measured joints at capture (A1, A2, E1, A3, A4, A5, A6), rad.
    pub q_rad: [f64; 7],
    /// Camera (OpenCV axes) → base at capture, row-major 4×4.
    pub t_base_camera: [f64; 16],
}

impl Default for FrameHeader {
    fn default() -> Self {
        FrameHeader {
            seq: 0,
            source_seq: 0,
            capture_robot_time_ns: 0,
            capture_wall_time_ns: 0,
            width: 0,
            height: 0,
            stride: 0,
            pixel_format: PixelFormat::Gray8 as u32,
            source: 0,
            flags: 0,
            q_rad: [0.0; 7],
            t_base_camera: [0.0; 16],
        }
    }
}

impl FrameHeader {
    /// A header for a tightly packed frame (stride = width × bytes per pixel), stamped now.
    pub fn new(seq: u64, width: u32, height: u32, format: PixelFormat) -> Self {
        FrameHeader {
            seq,
            width,
            height,
            stride: width * format.bytes_per_pixel() as u32,
            pixel_format: format as u32,
            capture_wall_time_ns: monotonic_ns(),
            ..Default::default()
        }
    }
    /// Bytes of pixel data the header describes (stride × height).
    pub fn byte_len(&self) -> usize {
        self.stride as usize * self.height as usize
    }
    /// The pixel format, if known.
    pub fn format(&self) -> Option<PixelFormat> {
        PixelFormat::from_u32(self.pixel_format)
    }
    /// The camera pose at capture (camera → base): from the header when it carries one, else
    /// the forward kinematics of its joints with the hand-eye transform `t_flange_camera`.
    pub fn camera_pose(
        &self,
        t_flange_camera: &nalgebra::Isometry3<f64>,
    ) -> Option<nalgebra::Isometry3<f64>> {
        use nalgebra::{Matrix4, Rotation3, Translation3, UnitQuaternion};
        if self.flags & FRAME_POSE_VALID != 0 {
            let m = Matrix4::from_row_slice(&self.t_base_camera);
            let rot = Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
            Some(nalgebra::Isometry3::from_parts(
                Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
                UnitQuaternion::from_rotation_matrix(&rot),
            ))
        } else if self.flags & FRAME_JOINTS_VALID != 0 {
            Some(crate::kinematics::Lbr4::default().fk_flange(&self.q_rad) * t_flange_camera)
        } else {
            None
        }
    }
    /// Checks the header against a payload length: a known pixel format, stride ≥ width × bpp,
    /// and `payload_len == stride × height`.
    pub fn check(&self, payload_len: usize) -> Result<(), String> {
        let f = self
            .format()
            .ok_or_else(|| format!("unknown pixel_format {}", self.pixel_format))?;
        if (self.stride as usize) < self.width as usize * f.bytes_per_pixel() {
            return Err(format!(
                "stride {} < width {} × {} bytes",
                self.stride,
                self.width,
                f.bytes_per_pixel()
            ));
        }
        if payload_len != self.byte_len() {
            return Err(format!(
                "payload {} bytes but stride × height = {}",
                payload_len,
                self.byte_len()
            ));
        }
        Ok(())
    }
}

/// A frame service handle.
pub type FrameService = PortFactory<ipc::Service, [u8], FrameHeader>;
/// A frame publisher.
pub type FramePublisher = Publisher<ipc::Service, [u8], FrameHeader>;
/// A frame subscriber.
pub type FrameSubscriber = Subscriber<ipc::Service, [u8], FrameHeader>;

fn open_frames(
    node: &Node<ipc::Service>,
    service: &str,
    max_subscribers: usize,
) -> Result<FrameService, IpcError> {
    let name = service_name(service)?;
    retry_open(service, || {
        node.service_builder(&name)
            .publish_subscribe::<[u8]>()
            .user_header::<FrameHeader>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(FRAME_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(1)
            .max_publishers(2)
            .max_subscribers(max_subscribers)
            .max_nodes(max_subscribers + 4)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
}

/// Opens (or creates) `camera/frame`: up to 2 publishers (a restarted grabber may overlap its
/// dead predecessor), [`CAMERA_FRAME_MAX_SUBSCRIBERS`] subscribers, [`FRAME_BUFFER`] frames each,
/// history 1, safe overflow.
pub fn open_camera_frame(node: &Node<ipc::Service>) -> Result<FrameService, IpcError> {
    open_frames(node, CAMERA_FRAME, CAMERA_FRAME_MAX_SUBSCRIBERS)
}

/// Opens (or creates) `sim/frame` with the same QoS as `camera/frame` and
/// [`SIM_FRAME_MAX_SUBSCRIBERS`] subscribers.
pub fn open_sim_frame(node: &Node<ipc::Service>) -> Result<FrameService, IpcError> {
    open_frames(node, SIM_FRAME, SIM_FRAME_MAX_SUBSCRIBERS)
}

/// The one way to create a frame publisher: static allocation for [`MAX_FRAME_BYTES`], 2 loans.
/// With safe overflow the publisher never blocks on a slow subscriber.
pub fn frame_publisher(svc: &FrameService) -> Result<FramePublisher, IpcError> {
    svc.publisher_builder()
        .initial_max_slice_len(MAX_FRAME_BYTES)
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(2)
        .create()
        .map_err(|e| IpcError::Service {
            service: "frame publisher".into(),
            message: format!("{e:?}"),
        })
}

/// A frame subscriber with the service's buffer and a history request of 1.
pub fn frame_subscriber(svc: &FrameService) -> Result<FrameSubscriber, IpcError> {
    svc.subscriber_builder()
        .buffer_size(FRAME_BUFFER)
        .create()
        .map_err(|e| IpcError::Service {
            service: "frame subscriber".into(),
            message: format!("{e:?}"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::{IpcSetup, create_node};

    #[test]
    fn header_check_and_roundtrip_over_iceoryx2() {
        let h = FrameHeader::new(7, 640, 480, PixelFormat::Bgr8);
        assert_eq!(h.stride, 1920);
        assert!(h.check(640 * 480 * 3).is_ok());
        assert!(h.check(640 * 480).is_err());
        assert!(h.capture_wall_time_ns > 0);

        let cfg = IpcSetup::unique_for_test("frame_roundtrip")
            .config()
            .unwrap();
        let node = create_node(&cfg, "frame-test").unwrap();
        let svc = open_camera_frame(&node).unwrap();
        let publisher = frame_publisher(&svc).unwrap();
        let sub = frame_subscriber(&svc).unwrap();
        // safe overflow: publishing more than the buffer never blocks, the newest frames survive
        for seq in 1..=5u64 {
            let px: Vec<u8> = (0..640 * 480)
                .map(|i| ((i as u64 + seq) % 251) as u8)
                .collect();
            let mut s = publisher.loan_slice_uninit(px.len()).unwrap();
            *s.user_header_mut() = FrameHeader::new(seq, 640, 480, PixelFormat::Gray8);
            s.write_from_slice(&px).send().unwrap();
        }
        let mut got = Vec::new();
        while let Some(f) = sub.receive().unwrap() {
            let h = *f.user_header();
            assert!(h.check(f.payload().len()).is_ok());
            assert_eq!(f.payload()[1], ((1 + h.seq) % 251) as u8);
            got.push(h.seq);
        }
        assert_eq!(got, vec![4, 5]);
    }
}
