//! What a client sends: a [`Request`], wrapped in a [`Call`] with its
//! optional correlation value [`Req`].

use serde::de::{Deserializer, Error as _, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use serde_json::{Map, Number, Value};

/// A request, tagged by `"cmd"`: `{"cmd":"get","id":"capture-…"}`.
///
/// Unknown fields are refused (`deny_unknown_fields`); the correlation
/// field `"req"` is not the request's but its [`Call`]'s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "lowercase", deny_unknown_fields)]
pub enum Request {
    /// The daemon's state: idle or capturing, the queue, counts.
    Status,
    /// Queue a capture; `stops` (exposures as in the config, e.g. "1/200")
    /// and `auto` override the config's plan for this job.
    Capture {
        /// Derive the stops by metering.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        auto: Option<bool>,
        /// The stops, in the config's syntax.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stops: Option<Vec<String>>,
        /// The operator's name for the capture (at most 200 characters,
        /// none of them control characters), kept in its manifest.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        label: Option<String>,
        /// Where the probe stands for this capture (metres, in the probe's
        /// frame), instead of the config's `probe.position_m`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        position_m: Option<[f64; 3]>,
    },
    /// Calibrate the camera live (queued like a capture; the camera is
    /// the capture thread's): `board` as `lightprobe calibrate --board`,
    /// `views` distinct views (default 20). Writes `calibration-<job>/
    /// camera.yml` in the captures folder.
    Calibrate {
        /// `chessboard:COLSxROWS:SQUARE_M` or `charuco:…`.
        board: String,
        /// Views to collect.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        views: Option<usize>,
    },
    /// The captures on disk: complete and failed.
    List,
    /// The live preview's latest [`crate::api::Aim`]: the ball's circle,
    /// the focus, and the ball's clip at the plan's shortest and longest
    /// stops. Asking keeps the preview running for 5 s more; it runs on the
    /// capture thread while no job has the camera.
    Aim,
    /// One capture's manifest.
    Get {
        /// Its folder name, as `list` gives it.
        id: String,
    },
    /// Cancel a job: the running one, or a queued one by id.
    Cancel {
        /// The job; none: the running one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        id: Option<String>,
    },
    /// Stream events (progress, captures, new illumination) on this
    /// connection from now on.
    Subscribe,
    /// The operator did what a `waiting` job asked (the `nd_od` ND filter
    /// is fitted, or taken off): the job goes on. An error for a job that
    /// is not waiting for it.
    Confirm {
        /// The waiting job.
        id: String,
    },
    /// Delete a finished capture (complete or failed) by its folder name,
    /// as `list` gives it. One still being shot or processed is not
    /// finished, and cannot be deleted.
    Delete {
        /// Its folder name.
        id: String,
    },
}

/// A correlation value: any JSON string or number a client puts in a
/// request's `"req"`, echoed as `"req"` in the reply to it. A number comes
/// back as the same JSON number (an integer beyond 64 bits as the nearest
/// `f64`).
#[derive(Clone, Debug, PartialEq)]
pub enum Req {
    /// A JSON number.
    Number(Number),
    /// A JSON string.
    Text(String),
}

impl From<&str> for Req {
    fn from(s: &str) -> Req {
        Req::Text(s.to_string())
    }
}

impl From<String> for Req {
    fn from(s: String) -> Req {
        Req::Text(s)
    }
}

impl From<u64> for Req {
    fn from(n: u64) -> Req {
        Req::Number(n.into())
    }
}

impl From<i64> for Req {
    fn from(n: i64) -> Req {
        Req::Number(n.into())
    }
}

impl Serialize for Req {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Req::Number(n) => n.serialize(s),
            Req::Text(t) => s.serialize_str(t),
        }
    }
}

impl<'de> Deserialize<'de> for Req {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Req, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Req;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a string or a number")
            }
            fn visit_u64<E>(self, n: u64) -> Result<Req, E> {
                Ok(Req::Number(n.into()))
            }
            fn visit_i64<E>(self, n: i64) -> Result<Req, E> {
                Ok(Req::Number(n.into()))
            }
            fn visit_f64<E: serde::de::Error>(self, x: f64) -> Result<Req, E> {
                Number::from_f64(x)
                    .map(Req::Number)
                    .ok_or_else(|| E::custom("req: a number must be finite"))
            }
            fn visit_str<E>(self, s: &str) -> Result<Req, E> {
                Ok(Req::Text(s.to_string()))
            }
            fn visit_string<E>(self, s: String) -> Result<Req, E> {
                Ok(Req::Text(s))
            }
        }
        d.deserialize_any(V)
    }
}

impl Req {
    /// Takes `"req"` out of a request object: none when it is absent or
    /// `null`, an error when it is neither a string nor a number.
    pub fn take(object: &mut Map<String, Value>) -> Result<Option<Req>, serde_json::Error> {
        match object.remove("req") {
            None | Some(Value::Null) => Ok(None),
            Some(v) => Req::deserialize(v).map(Some),
        }
    }
}

/// One request line: the request, and the correlation value its reply
/// echoes. On the wire the request's fields and `"req"` share one object:
/// `{"cmd":"status","req":"a1"}`.
#[derive(Clone, Debug, PartialEq)]
pub struct Call {
    /// Echoed in the reply; none: the reply has no `"req"`.
    pub req: Option<Req>,
    /// What is asked.
    pub request: Request,
}

impl From<Request> for Call {
    fn from(request: Request) -> Call {
        Call { req: None, request }
    }
}

impl Serialize for Call {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Wire<'a> {
            #[serde(flatten)]
            request: &'a Request,
            #[serde(skip_serializing_if = "Option::is_none")]
            req: Option<&'a Req>,
        }
        Wire {
            request: &self.request,
            req: self.req.as_ref(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Call {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Call, D::Error> {
        let mut object = Map::deserialize(d)?;
        let req = Req::take(&mut object).map_err(D::Error::custom)?;
        let request = Request::deserialize(Value::Object(object)).map_err(D::Error::custom)?;
        Ok(Call { req, request })
    }
}
