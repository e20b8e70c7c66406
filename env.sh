# Source this file (`source env.sh`) to get a shell where every ballplate node,
# tool and test runs: the ROS 2 Jazzy underlay, the project's venv and the
# colcon workspace overlay.  `make setup` must have run once.
_bp_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

if [ -f /opt/ros/jazzy/setup.bash ]; then
    # Native install: the system ROS is the underlay; the venv (made with
    # --system-site-packages) only adds the pinned Python dependencies.
    # shellcheck disable=SC1091
    source /opt/ros/jazzy/setup.bash
else
    # Pip-wheel install: the wheels put share/<pkg>/msg and the ament index
    # under the venv prefix, and nothing else tells ROS to look there.
    case ":${AMENT_PREFIX_PATH:-}:" in
        *":$_bp_root/.venv:"*) ;;
        *) export AMENT_PREFIX_PATH="$_bp_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
    esac
fi
case ":$PATH:" in
    *":$_bp_root/.venv/bin:"*) ;;
    *) export PATH="$_bp_root/.venv/bin:$PATH" ;;
esac
export VIRTUAL_ENV="$_bp_root/.venv"

if [ -f "$_bp_root/ros2_ws/install/setup.bash" ]; then
    # shellcheck disable=SC1091
    source "$_bp_root/ros2_ws/install/setup.bash"
fi

# Keep discovery on this machine unless the user asked for more.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _bp_root
