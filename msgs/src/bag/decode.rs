//! Typed decoding by type name: raw CDR of any message type this crate defines to a
//! `serde_json::Value` (for `bag_replay --echo`, tests and tools that meet types only
//! at run time).

use serde_json::Value;

use crate::cdr::CdrError;
use crate::ros_message::RosMessage;

macro_rules! dispatch {
    ($name:expr, $bytes:expr, [$($ty:ty),* $(,)?]) => {{
        let name: &str = $name;
        $(
            if name == <$ty as RosMessage>::type_name() {
                let msg: $ty = crate::cdr::from_cdr::<$ty>($bytes)?;
                return Ok(Some(serde_json::to_value(&msg).unwrap_or(Value::Null)));
            }
        )*
        return Ok(None);
    }};
}

macro_rules! names_of {
    ([$($ty:ty),* $(,)?]) => {
        vec![$(<$ty as RosMessage>::type_name()),*]
    };
}

/// Normalises `pkg/Type` to `pkg/msg/Type` (both spellings occur in the wild).
pub fn normalise_type_name(type_name: &str) -> String {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => type_name.to_owned(),
    }
}

/// Every type name [`decode_value`] knows, `pkg/msg/Type`.
pub fn known_types() -> Vec<String> {
    crate::for_each_message_type!(names_of)
}

/// True when [`decode_value`] can decode this type.
pub fn is_known(type_name: &str) -> bool {
    let name = normalise_type_name(type_name);
    known_types().contains(&name)
}

/// Decodes CDR (with its encapsulation header) of the named type; `Ok(None)` when the
/// type is not one this crate defines.
pub fn decode_value(type_name: &str, cdr: &[u8]) -> Result<Option<Value>, CdrError> {
    let name = normalise_type_name(type_name);
    crate::for_each_message_type!(dispatch, name.as_str(), cdr)
}

/// Replaces every array longer than `max` elements by its first `max` elements and a
/// string saying how many there were, as `ros2 topic echo` shortens long arrays.
pub fn shorten_arrays(value: &mut Value, max: usize) {
    match value {
        Value::Array(items) => {
            if items.len() > max {
                let total = items.len();
                items.truncate(max);
                items.push(Value::String(format!("... ({total} elements)")));
            }
            for item in items.iter_mut() {
                shorten_arrays(item, max);
            }
        }
        Value::Object(map) => {
            for (_, v) in map.iter_mut() {
                shorten_arrays(v, max);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor_msgs;

    #[test]
    fn decodes_by_name_and_shortens() {
        let img = sensor_msgs::Image {
            height: 1,
            width: 40,
            encoding: "mono8".into(),
            step: 40,
            data: (0..40).collect(),
            ..Default::default()
        };
        let cdr = crate::cdr::to_cdr(&img).unwrap();
        let mut v = decode_value("sensor_msgs/Image", &cdr).unwrap().unwrap();
        assert_eq!(v["width"], 40);
        assert_eq!(v["data"].as_array().unwrap().len(), 40);
        shorten_arrays(&mut v, 8);
        let data = v["data"].as_array().unwrap();
        assert_eq!(data.len(), 9);
        assert_eq!(data[8], "... (40 elements)");
        assert!(decode_value("my_pkg/msg/Thing", &cdr).unwrap().is_none());
        assert!(decode_value("nav_msgs/msg/Odometry", &cdr[..6]).is_err());
        assert!(is_known("tf2_msgs/msg/TFMessage"));
    }
}
