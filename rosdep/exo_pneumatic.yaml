# rosdep rules for the keys of package.xml that ros/rosdistro does not define: Python packages
# that only PyPI provides for Ubuntu noble (ROS 2 Jazzy) and Debian.  A lab adds this file to
# its rosdep sources once (README, "With a system ROS 2 Jazzy"), then runs `rosdep update`:
#   echo "yaml file://$HOME/exo_ws/src/exo_pneumatic/rosdep/exo_pneumatic.yaml" \
#     | sudo tee /etc/ros/rosdep/sources.list.d/50-exo-pneumatic.list
# The "-pip" suffix is rosdistro's own convention for keys installed with pip.
# test/test_dependencies.py checks every package.xml key against this file and rosdistro.
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
python3-zstandard-pip:
  debian:
    pip:
      packages: [zstandard]
  ubuntu:
    pip:
      packages: [zstandard]
