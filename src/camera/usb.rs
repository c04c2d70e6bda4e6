//! USB presence and reset for the cameras, through crate `rusb` 0.9
//! (libusb 1.0) and sysfs.
//!
//! In: a `VID:PID` ([`UsbId`]) or a V4L2 node. Out: the devices on the bus
//! ([`UsbBus::list`]), a port reset ([`UsbBus::reset`]), and the USB device
//! behind a V4L2 node ([`usb_of_v4l2_node`]).
//!
//! - **Presence** is read by listing the bus, which the daemon does every
//!   `service.usb_poll_ms` ([`crate::service::devices`]): from sysfs
//!   (`/sys/bus/usb/devices`, [`sysfs_usb_devices`]), else libusb
//!   (`libusb_get_device_list`). Listing opens no device, so it needs no
//!   permission on `/dev/bus/usb`. libusb alone goes stale without udevd
//!   (its list follows udev's events): found with `lightprobe sim-uvc` in a
//!   VM, where an unplugged camera stayed listed.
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

/// The USB devices sysfs lists under `sys/bus/usb/devices` (each entry
/// with `busnum`, `devnum`, `idVendor` and `idProduct`: devices, not
/// interfaces), sorted by bus and address; `None` if the folder cannot be
/// read (no sysfs).
pub fn sysfs_usb_devices(sys: &Path) -> Option<Vec<UsbDevice>> {
    let dir = sys.join("bus/usb/devices");
    let mut out: Vec<UsbDevice> = std::fs::read_dir(&dir)
        .ok()?
        .flatten()
        .filter_map(|e| {
            let d = e.path();
            let num = |n: &str, radix| read_attr(&d, n).and_then(|v| u32::from_str_radix(&v, radix).ok());
            Some(UsbDevice {
                bus: u8::try_from(num("busnum", 10)?).ok()?,
                address: u8::try_from(num("devnum", 10)?).ok()?,
                vendor: u16::try_from(num("idVendor", 16)?).ok()?,
                product: u16::try_from(num("idProduct", 16)?).ok()?,
            })
        })
        .collect();
    out.sort_by_key(|d| (d.bus, d.address));
    Some(out)
}

impl UsbBus for RusbBus {
    /// From sysfs, what the kernel knows now; from libusb where there is no
    /// sysfs. libusb's own list is kept current by udev's events, which a
    /// system without udevd (an initramfs, a container) never sends: there
    /// it would show an unplugged camera as present for ever.
    fn list(&self) -> Result<Vec<UsbDevice>, CameraError> {
        if let Some(list) = sysfs_usb_devices(Path::new("/sys")) {
            return Ok(list);
        }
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

/// The names under `sys/class/video4linux` (`video0`, `video1`, …), in
/// numeric order; none when it cannot be read.
fn v4l2_names(sys: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(sys.join("class/video4linux"))
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort_by_key(|n| (n.len(), n.clone()));
    names
}

/// The V4L2 nodes sysfs lists under `sys/class/video4linux`, sorted, each
/// as its node under `dev` with its USB device (or why it has none).
pub fn v4l2_nodes(sys: &Path, dev: &Path) -> Vec<(std::path::PathBuf, Result<UsbDevice, CameraError>)> {
    v4l2_names(sys)
        .into_iter()
        .map(|n| {
            let node = dev.join(&n);
            let usb = usb_of_v4l2_node(&node, sys);
            (node, usb)
        })
        .collect()
}

/// A V4L2 device named by its USB identity instead of its node:
/// `usb:VID:PID` or `usb:VID:PID:SERIAL` (node numbers shift on every
/// re-plug; this name does not).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UsbNodeSpec {
    /// Vendor and product.
    pub id: UsbId,
    /// The USB serial number, when given.
    pub serial: Option<String>,
}

impl UsbNodeSpec {
    /// Parses `usb:VID:PID[:SERIAL]`; `None` for anything else (a path).
    pub fn parse(path: &Path) -> Option<UsbNodeSpec> {
        let rest = path.to_str()?.strip_prefix("usb:")?;
        let mut parts = rest.splitn(3, ':');
        let (v, p) = (parts.next()?, parts.next()?);
        Some(UsbNodeSpec {
            id: UsbId::parse(&format!("{v}:{p}"))?,
            serial: parts.next().map(str::to_string),
        })
    }
}

/// The video-capture node (`/dev/videoN` under `dev`) of the USB camera
/// `spec`, from sysfs under `sys`: the first `video4linux` entry with
/// `index` 0 (UVC's second node carries metadata) below a USB device with
/// that vendor, product (and serial).
pub fn find_v4l2_node(spec: &UsbNodeSpec, sys: &Path, dev: &Path) -> Option<std::path::PathBuf> {
    let class = sys.join("class/video4linux");
    v4l2_names(sys).into_iter().find_map(|name| {
        let entry = std::fs::canonicalize(class.join(&name)).ok()?;
        if read_attr(&entry, "index").as_deref() != Some("0") {
            return None;
        }
        let usb = entry.ancestors().skip(1).find(|a| a.join("idVendor").is_file())?;
        let hex = |n: &str| read_attr(usb, n).and_then(|v| u16::from_str_radix(&v, 16).ok());
        let ours = hex("idVendor") == Some(spec.id.vendor)
            && hex("idProduct") == Some(spec.id.product)
            && spec
                .serial
                .as_deref()
                .is_none_or(|s| read_attr(usb, "serial").as_deref() == Some(s));
        let node = dev.join(&name);
        (ours && node.exists()).then_some(node)
    })
}

/// The node a configured V4L2 device names: a `usb:VID:PID[:SERIAL]`
/// looked up in `/sys` ([`find_v4l2_node`]), or the path as it is.
pub fn resolve_v4l2_device(path: &Path) -> Result<std::path::PathBuf, CameraError> {
    match UsbNodeSpec::parse(path) {
        None => Ok(path.to_path_buf()),
        Some(spec) => find_v4l2_node(&spec, Path::new("/sys"), Path::new("/dev")).ok_or_else(|| {
            CameraError::Disconnected {
                camera: path.display().to_string(),
                detail: format!(
                    "no V4L2 capture node belongs to USB device {}{}: is it plugged in and bound by uvcvideo                      (`lightprobe devices`)?",
                    spec.id,
                    spec.serial.map(|s| format!(" serial {s}")).unwrap_or_default()
                ),
            }
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sysfs_lists_devices_not_interfaces() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path().join("bus/usb/devices");
        let put = |name: &str, attrs: &[(&str, &str)]| {
            std::fs::create_dir_all(d.join(name)).unwrap();
            for (k, v) in attrs {
                std::fs::write(d.join(name).join(k), format!("{v}\n")).unwrap();
            }
        };
        put(
            "usb1",
            &[
                ("busnum", "1"),
                ("devnum", "1"),
                ("idVendor", "1d6b"),
                ("idProduct", "0002"),
            ],
        );
        put(
            "1-1",
            &[
                ("busnum", "1"),
                ("devnum", "3"),
                ("idVendor", "1209"),
                ("idProduct", "0001"),
            ],
        );
        put("1-1:1.0", &[("bInterfaceClass", "0e")]);
        let list = sysfs_usb_devices(t.path()).unwrap();
        assert_eq!(list.len(), 2, "{list:?}");
        assert_eq!(list[1].to_string(), "1209:0001 (bus 1 address 3)");
        assert!(sysfs_usb_devices(&t.path().join("none")).is_none());
    }

    #[test]
    fn usb_node_specs_parse() {
        let s = UsbNodeSpec::parse(Path::new("usb:1209:0001:sim-1")).unwrap();
        assert_eq!(
            (s.id.to_string(), s.serial.as_deref()),
            ("1209:0001".into(), Some("sim-1"))
        );
        assert_eq!(UsbNodeSpec::parse(Path::new("usb:1209:0001")).unwrap().serial, None);
        for bad in ["/dev/video0", "usb:1209", "usb:xyz:0001", "video0"] {
            assert!(UsbNodeSpec::parse(Path::new(bad)).is_none(), "{bad}");
        }
    }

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
