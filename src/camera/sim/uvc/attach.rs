//! Attaching to the kernel's USB/IP virtual host controller (`vhci-hcd`)
//! through sysfs, and finding the V4L2 node `uvcvideo` makes.
//!
//! Source: Linux `drivers/usb/usbip/vhci_sysfs.c` (6.1) and
//! `Documentation/usb/usbip_protocol.rst`. `status` lists the ports
//! (`hub port sta spd dev sockfd local_busid`; `sta` 4 is
//! `VDEV_ST_NULL`, a free port; `hs` ports take high-speed devices).
//! `attach` takes `PORT SOCKFD DEVID SPEED`: the kernel looks the socket up
//! by its file descriptor in the writing process (it must be a stream
//! socket; a Unix socket pair is one), keeps its own reference, and speaks
//! USB/IP over it from then on. `detach` takes the port; the kernel shuts
//! its end of the socket down.
//!
//! The node: `uvcvideo` registers a video node and a metadata node; node
//! numbers shift on every re-plug and the VM runs no udevd, so the node is
//! found in sysfs (`/sys/class/video4linux/videoN`, `index` 0 is the video
//! node) under the USB device with our vendor, product and serial.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::descriptors::{PRODUCT, VENDOR};
use crate::camera::usb::{find_v4l2_node, UsbId, UsbNodeSpec};
use crate::error::CameraError;

/// `USB_SPEED_HIGH` (`include/uapi/linux/usb/ch9.h`).
const SPEED_HIGH: u32 = 3;
/// `VDEV_ST_NULL`: a free port.
const PORT_FREE: u32 = 4;

/// The virtual host controller's sysfs directory.
#[derive(Clone, Debug)]
pub struct Vhci {
    dir: PathBuf,
}

fn usb_err(context: &str, detail: String) -> CameraError {
    CameraError::Usb {
        device: "vhci_hcd.0".into(),
        context: context.into(),
        detail,
    }
}

impl Vhci {
    /// The first controller, `/sys/devices/platform/vhci_hcd.0`, or why it
    /// is not there.
    pub fn find(sys: &Path) -> Result<Vhci, CameraError> {
        let dir = sys.join("devices/platform/vhci_hcd.0");
        if !dir.join("attach").exists() {
            return Err(usb_err(
                "find the USB/IP host controller",
                format!(
                    "{} is missing: load the driver with `modprobe vhci-hcd` (as root)",
                    dir.display()
                ),
            ));
        }
        Ok(Vhci { dir })
    }

    /// A free high-speed port, read from `status` (and `status.N` on
    /// kernels that split it).
    pub fn free_port(&self) -> Result<u32, CameraError> {
        let mut text = String::new();
        let mut files = vec![self.dir.join("status")];
        files.extend((1..8).map(|i| self.dir.join(format!("status.{i}"))));
        for f in files.iter().filter(|f| f.exists()) {
            text += &std::fs::read_to_string(f)
                .map_err(|e| usb_err("read the USB/IP ports", format!("{}: {e}", f.display())))?;
        }
        parse_free_port(&text).ok_or_else(|| {
            usb_err(
                "find a free USB/IP port",
                "every high-speed port of vhci_hcd is in use: detach one (`usbip port`) or load the \
                 driver with more (`modprobe vhci-hcd nports=16`)"
                    .into(),
            )
        })
    }

    /// Hands the connected socket `fd` to the kernel as device `devid` on
    /// `port`.
    pub fn attach(&self, port: u32, fd: i32, devid: u32) -> Result<(), CameraError> {
        let line = format!("{port} {fd} {devid} {SPEED_HIGH}");
        std::fs::write(self.dir.join("attach"), &line).map_err(|e| {
            usb_err(
                "attach to vhci_hcd",
                format!("writing `{line}` to attach: {e} (needs root, and a free port)"),
            )
        })
    }

    /// Unplugs the device on `port`.
    pub fn detach(&self, port: u32) -> Result<(), CameraError> {
        std::fs::write(self.dir.join("detach"), port.to_string())
            .map_err(|e| usb_err("detach from vhci_hcd", format!("port {port}: {e}")))
    }
}

/// The first free `hs` port in a `status` listing.
fn parse_free_port(status: &str) -> Option<u32> {
    status.lines().find_map(|line| {
        let mut f = line.split_whitespace();
        let (hub, port, sta) = (f.next()?, f.next()?, f.next()?);
        let free = hub == "hs" && sta.parse::<u32>().ok()? == PORT_FREE;
        free.then(|| port.parse().ok()).flatten()
    })
}

/// The video-capture node of the simulated camera with serial `serial`, if
/// `uvcvideo` has made it: `/dev/videoN` (under `dev`).
pub fn find_node(sys: &Path, dev: &Path, serial: &str) -> Option<PathBuf> {
    let spec = UsbNodeSpec {
        id: UsbId {
            vendor: VENDOR,
            product: PRODUCT,
        },
        serial: Some(serial.to_string()),
    };
    find_v4l2_node(&spec, sys, dev)
}

/// Waits up to `timeout` for [`find_node`].
pub fn wait_for_node(sys: &Path, dev: &Path, serial: &str, timeout: Duration) -> Result<PathBuf, CameraError> {
    let start = Instant::now();
    loop {
        if let Some(n) = find_node(sys, dev, serial) {
            return Ok(n);
        }
        if start.elapsed() > timeout {
            return Err(usb_err(
                "find the simulated camera's V4L2 node",
                format!(
                    "no /dev/video* for {VENDOR:04x}:{PRODUCT:04x} serial {serial} after {timeout:?}: is \
                     uvcvideo loaded (`modprobe uvcvideo`)? `dmesg` says why the kernel refused the device"
                ),
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_free_high_speed_port_is_chosen() {
        let status = "hub port sta spd dev      sockfd local_busid\n\
                      hs  0000 006 003 00010002 000004 1-1\n\
                      hs  0001 004 000 00000000 000000 0-0\n\
                      ss  0008 004 000 00000000 000000 0-0\n";
        assert_eq!(parse_free_port(status), Some(1));
        let full = "hub port sta spd dev sockfd local_busid\nhs 0000 006 003 1 4 1-1\nss 0008 004 0 0 0 0-0\n";
        assert_eq!(
            parse_free_port(full),
            None,
            "super-speed ports do not take a high-speed camera"
        );
    }

    /// A sysfs tree as the kernel lays it out for our camera on vhci's bus 3.
    #[test]
    fn the_node_is_found_by_vendor_product_and_serial_not_the_metadata_node() {
        let t = tempfile::tempdir().unwrap();
        let (sys, dev) = (t.path().join("sys"), t.path().join("dev"));
        let usb = sys.join("devices/platform/vhci_hcd.0/usb3/3-1");
        for (n, index) in [("video1", "1"), ("video2", "0")] {
            let d = usb.join("3-1:1.0/video4linux").join(n);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("index"), index).unwrap();
            std::fs::create_dir_all(sys.join("class/video4linux")).unwrap();
            std::os::unix::fs::symlink(&d, sys.join("class/video4linux").join(n)).unwrap();
        }
        std::fs::write(usb.join("idVendor"), "1209\n").unwrap();
        std::fs::write(usb.join("idProduct"), "0001\n").unwrap();
        std::fs::write(usb.join("serial"), "sim-1\n").unwrap();
        std::fs::create_dir_all(&dev).unwrap();
        assert_eq!(find_node(&sys, &dev, "sim-1"), None, "no device node yet");
        for n in ["video1", "video2"] {
            std::fs::write(dev.join(n), "").unwrap();
        }
        assert_eq!(find_node(&sys, &dev, "sim-1"), Some(dev.join("video2")));
        assert_eq!(find_node(&sys, &dev, "sim-2"), None, "another serial");
        let e = wait_for_node(&sys, &dev, "sim-2", Duration::from_millis(60)).unwrap_err();
        assert!(e.to_string().contains("modprobe uvcvideo"), "{e}");
    }
}
