"""pyserial URL handlers of the project (``serial.protocol_handler_packages`` lists this
package once hardware/virtual_port.py is imported)."""
