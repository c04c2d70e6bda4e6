//! USB presence and reset for the cameras, through crate `rusb` 0.9
//! (libusb 1.0) and sysfs.
//!
//! In: a `VID:PID` ([`UsbId`]) or a V4L2 node. Out: the devices on the bus
//! ([`UsbBus::list`]), a port reset ([`UsbBus::reset`]), and the USB device
//! behind a V4L2 node ([`usb_of_v4l2_node`]).
//!
//! - **Presence** is read by listing the bus (`libusb_get_device_list`),
//!   which the daemon does every `service.usb_poll_ms`
//!   ([`crate::service::devices`]). Listing works without opening a device,
//!   so it needs no permission on `/dev/bus/usb`.
//! - **Reset** is `libusb_reset_device` (`USBDEVFS_RESET`): the hub port is
//!   reset and the kernel re-probes the drivers, so a UVC camera that has
//!   stopped sending frames comes back as a fresh V4L2 node. libusb answers
//!   `LIBUSB_ERROR_NOT_FOUND` when the device re-enumerated (its handle is
//!   stale): that is a success here. Opening the device needs write access to
//!   its `/dev/bus/usb/BBB/DDD` node, which `udev/70-lightprobe.rules` grants
//!   to the `video` group.
//! - **Node → device.** `/sys/class/video4linux/videoN` links to the node's
//!   place in the device tree, under the UVC interface (`1-1:1.0`) under
//!   the USB device (`1-1`), whose `busnum`, `devnum`, `idVendor` and
//!   `idProduct` identify it on the bus (the sysfs ABI,
//!   `Documentation/ABI/stable/sysfs-bus-usb`).
//!
//! Sources: the libusb 1.0 API reference (`libusb_reset_device`,
//! `libusb_get_device_list`), rusb 0.9 docs, Linux `usbdevfs` and sysfs ABI.

use std::fmt;
use std::path::Path;

use crate::error::CameraError;

/// A USB vendor and product id, written `046d:082d` (hexadecimal).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UsbId {
    /// `idVendor`.
    pub vendor: u16,
    /// `idProduct`.
    pub product: u16,
}

impl UsbId {
    /// Parses `VID:PID` in hexadecimal (`046d:082d`).
    pub fn parse(text: &str) -> Option<UsbId> {
        let (v, p) = text.trim().split_once(':')?;
        let hex = |s: &str| (s.len() == 4).then(|| u16::from_str_radix(s, 16).ok()).flatten();
        Some(UsbId {
            vendor: hex(v)?,
            product: hex(p)?,
        })
    }
}

impl fmt::Display for UsbId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:04x}:{:04x}", self.vendor, self.product)
    }
}

/// One device on the bus.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct UsbDevice {
    /// Bus number.
    pub bus: u8,
    /// Address on the bus (changes on every re-enumeration).
    pub address: u8,
    /// `idVendor`.
    pub vendor: u16,
    /// `idProduct`.
    pub product: u16,
}

impl UsbDevice {
    /// Its vendor and product.
    pub fn id(&self) -> UsbId {
        UsbId {
            vendor: self.vendor,
            product: self.product,
        }
    }
}

impl fmt::Display for UsbDevice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (bus {} address {})", self.id(), self.bus, self.address)
    }
}

/// A USB bus: the real one ([`RusbBus`]) or the simulator's
/// ([`crate::camera::sim::usb::SimUsbBus`]).
pub trait UsbBus: Send + Sync {
    /// The devices attached now.
    fn list(&self) -> Result<Vec<UsbDevice>, CameraError>;
    /// Resets `device`'s port; the device re-enumerates.
    fn reset(&self, device: &UsbDevice) -> Result<(), CameraError>;
}

/// The host's USB bus through libusb.
#[derive(Clone, Copy, Debug, Default)]
pub struct RusbBus;

fn usb_error(device: String, context: &str, e: rusb::Error) -> CameraError {
    let hint = match e {
        rusb::Error::Access => {
            " (permission denied on /dev/bus/usb: install udev/70-lightprobe.rules and add the daemon's user to `video`)"
        }
        rusb::Error::NoDevice | rusb::Error::NotFound => " (the device is no longer on the bus: check the cable)",
        rusb::Error::Other | rusb::Error::NotSupported => {
            " (no usable usbfs: is /dev/bus/usb present? in a container, pass the USB devices through)"
        }
        _ => "",
    };
    CameraError::Usb {
        device,
        context: context.into(),
        detail: format!("{e}{hint}"),
    }
}

impl UsbBus for RusbBus {
    fn list(&self) -> Result<Vec<UsbDevice>, CameraError> {
        let list = rusb::devices().map_err(|e| usb_error("*".into(), "list the USB bus", e))?;
        let mut out = Vec::with_capacity(list.len());
        for d in list.iter() {
            // A device that vanishes between the listing and the read is skipped.
            if let Ok(desc) = d.device_descriptor() {
                out.push(UsbDevice {
                    bus: d.bus_number(),
                    address: d.address(),
                    vendor: desc.vendor_id(),
                    product: desc.product_id(),
                });
            }
        }
        Ok(out)
    }

    fn reset(&self, device: &UsbDevice) -> Result<(), CameraError> {
        let name = device.to_string();
        let list = rusb::devices().map_err(|e| usb_error(name.clone(), "list the USB bus", e))?;
        let d = list
            .iter()
            .find(|d| d.bus_number() == device.bus && d.address() == device.address)
            .ok_or_else(|| usb_error(name.clone(), "find the device to reset", rusb::Error::NotFound))?;
        let handle = d.open().map_err(|e| usb_error(name.clone(), "open for a reset", e))?;
        match handle.reset() {
            // NOT_FOUND: the device re-enumerated, which is what a reset is for.
            Ok(()) | Err(rusb::Error::NotFound) => Ok(()),
            Err(e) => Err(usb_error(name, "reset", e)),
        }
    }
}

fn read_attr(dir: &Path, name: &str) -> Option<String> {
    std::fs::read_to_string(dir.join(name))
        .ok()
        .map(|s| s.trim().to_string())
}

/// The USB device behind a V4L2 node (or a udev symlink to one), read from
/// sysfs under `sys` (`/sys` on a real system).
pub fn usb_of_v4l2_node(node: &Path, sys: &Path) -> Result<UsbDevice, CameraError> {
    let shown = node.display().to_string();
    let fail = |detail: String| CameraError::Usb {
        device: shown.clone(),
        context: "find the USB device behind the V4L2 node".into(),
        detail,
    };
    let real = crate::io::links::resolve(node).map_err(|e| fail(format!("{e} (is the camera plugged in?)")))?;
    let name = real
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| fail("not a device node".into()))?;
    // The class entry links into the device tree
    // (`devices/…/usb1/1-1/1-1:1.0/video4linux/video0`); the nearest
    // ancestor with `idVendor` and `busnum` is the USB device.
    let class = sys.join("class/video4linux").join(&name);
    let entry = crate::io::links::resolve(&class).map_err(|e| fail(format!("{}: {e}", class.display())))?;
    let root = crate::io::links::resolve(sys).unwrap_or_else(|_| sys.to_path_buf());
    let usb = entry
        .ancestors()
        .skip(1)
        .take_while(|a| a.starts_with(&root) && *a != root)
        .find(|a| a.join("idVendor").is_file() && a.join("busnum").is_file())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| entry.clone());
    let num = |attr: &str, radix: u32| -> Result<u32, CameraError> {
        let text = read_attr(&usb, attr).ok_or_else(|| {
            fail(format!(
                "{name} has no USB parent with `{attr}` in sysfs: not a USB camera?"
            ))
        })?;
        u32::from_str_radix(&text, radix).map_err(|_| fail(format!("sysfs `{attr}` of {name} reads {text:?}")))
    };
    let narrow = |v: u32, what: &str| u8::try_from(v).map_err(|_| fail(format!("sysfs `{what}` {v} is out of range")));
    Ok(UsbDevice {
        bus: narrow(num("busnum", 10)?, "busnum")?,
        address: narrow(num("devnum", 10)?, "devnum")?,
        vendor: num("idVendor", 16)? as u16,
        product: num("idProduct", 16)? as u16,
    })
}

/// The V4L2 nodes sysfs lists under `sys/class/video4linux`, sorted, each
/// as its node under `dev` with its USB device (or why it has none).
pub fn v4l2_nodes(sys: &Path, dev: &Path) -> Vec<(std::path::PathBuf, Result<UsbDevice, CameraError>)> {
    let mut names: Vec<String> = std::fs::read_dir(sys.join("class/video4linux"))
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort_by_key(|n| (n.len(), n.clone()));
    names
        .into_iter()
        .map(|n| {
            let node = dev.join(&n);
            let usb = usb_of_v4l2_node(&node, sys);
            (node, usb)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_parse_and_print() {
        let id = UsbId::parse("046d:082D").unwrap();
        assert_eq!((id.vendor, id.product), (0x046d, 0x082d));
        assert_eq!(id.to_string(), "046d:082d");
        for bad in ["", "046d", "46d:82d", "046d:082g", "046d-082d", "0046d:082d"] {
            assert!(UsbId::parse(bad).is_none(), "{bad}");
        }
    }

    /// A sysfs tree laid out as the kernel does for a C920 on bus 1.
    #[test]
    fn a_node_maps_to_its_usb_device_through_sysfs() {
        let root = tempfile::tempdir().unwrap();
        let sys = root.path().join("sys");
        let dev = sys.join("devices/pci0000:00/usb1/1-1");
        let intf = dev.join("1-1:1.0");
        std::fs::create_dir_all(intf.join("video4linux/video7")).unwrap();
        for (k, v) in [
            ("busnum", "1\n"),
            ("devnum", "12\n"),
            ("idVendor", "046d\n"),
            ("idProduct", "082d\n"),
        ] {
            std::fs::write(dev.join(k), v).unwrap();
        }
        std::fs::create_dir_all(sys.join("class/video4linux")).unwrap();
        let class = sys.join("class/video4linux/video7");
        std::os::unix::fs::symlink(intf.join("video4linux/video7"), &class).unwrap();
        // The node (here a plain file named like one) behind a udev-style link.
        let devdir = root.path().join("dev");
        std::fs::create_dir_all(devdir.join("lightprobe")).unwrap();
        std::fs::write(devdir.join("video7"), "").unwrap();
        let link = devdir.join("lightprobe/cam-ABC");
        std::os::unix::fs::symlink(devdir.join("video7"), &link).unwrap();

        let d = usb_of_v4l2_node(&link, &sys).unwrap();
        assert_eq!(
            d,
            UsbDevice {
                bus: 1,
                address: 12,
                vendor: 0x046d,
                product: 0x082d
            }
        );
        assert_eq!(d.to_string(), "046d:082d (bus 1 address 12)");

        // A node with no USB parent (vivid, a platform camera) is a clear error.
        std::fs::write(devdir.join("video8"), "").unwrap();
        std::fs::create_dir_all(sys.join("devices/platform/vivid.0/video4linux/video8")).unwrap();
        let platform = sys.join("devices/platform/vivid.0/video4linux/video8");
        std::os::unix::fs::symlink(platform, sys.join("class/video4linux/video8")).unwrap();
        let e = usb_of_v4l2_node(&devdir.join("video8"), &sys).unwrap_err().to_string();
        assert!(e.contains("not a USB camera"), "{e}");
        let e = usb_of_v4l2_node(&devdir.join("video9"), &sys).unwrap_err().to_string();
        assert!(e.contains("plugged in"), "{e}");
        let all = v4l2_nodes(&sys, &devdir);
        let shown: Vec<_> = all
            .iter()
            .map(|(n, u)| (n.clone(), u.as_ref().ok().map(|u| u.address)))
            .collect();
        assert_eq!(
            shown,
            [(devdir.join("video7"), Some(12)), (devdir.join("video8"), None)]
        );
    }

    #[test]
    fn resetting_a_device_not_on_the_bus_names_it() {
        let gone = UsbDevice {
            bus: 250,
            address: 250,
            vendor: 0x046d,
            product: 0x082d,
        };
        match RusbBus.reset(&gone) {
            Err(CameraError::Usb { device, detail, .. }) => {
                assert_eq!(device, "046d:082d (bus 250 address 250)");
                assert!(!detail.is_empty());
            }
            other => panic!("expected a USB error, got {other:?}"),
        }
    }
}
